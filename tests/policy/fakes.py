"""Shared helpers for the policy tests: a small robot API, episodes and a role-keyed model.

`FakeAPI` stands in for the PyBullet-backed `RobotAPI` so that the strategies' logic
is tested in milliseconds; the end-to-end tests use the real simulator. Test modules get
these helpers through fixtures (`make_episode`, `role_backend`, `episode_llm`), never by
importing this module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from capbench.core.errors import UnknownObjectError
from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.llm.base import CallKey, EpisodeLLM, LLMRequest, LLMResponse
from capbench.policy.base import Brief
from capbench.standin import ScriptedBackend
from capbench.tasks import Episode

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", -0.1, -0.4),
    ObjectSpec("blue block", "block", "blue", 0.1, -0.6),
    ObjectSpec("green bowl", "bowl", "green", 0.0, -0.5),
))


_CORNERS = ((0, 1), (1, 1), (0, 0), (1, 0))


def _denormalize(uv: Any) -> np.ndarray:
    return np.array([-0.25 + 0.5 * uv[0], -0.75 + 0.5 * uv[1]])


@dataclass
class FakeAPI:
    """CaP's API names over a dict of positions; moves are recorded, not simulated."""

    positions: dict[str, np.ndarray] = field(default_factory=lambda: {
        o.name: np.array([o.x, o.y]) for o in SCENE.objects})
    moves: list[tuple[Any, Any]] = field(default_factory=list)
    said: list[str] = field(default_factory=list)

    def namespace(self) -> dict[str, Any]:
        return {
            "get_obj_names": lambda: list(self.positions),
            "get_obj_pos": lambda name: self.positions[name].copy(),
            "is_obj_visible": lambda name: name in self.positions,
            "denormalize_xy": _denormalize,
            "get_corner_positions": lambda: np.array([_denormalize(uv) for uv in _CORNERS]),
            "put_first_on_second": self._put,
            "say": self.said.append,
            "np": np,
        }

    def _put(self, obj: Any, target: Any) -> None:
        for name in (obj, target):
            if isinstance(name, str) and name not in self.positions:
                raise UnknownObjectError(f"no object named {name!r}")
        self.moves.append((obj, target if isinstance(target, str) else tuple(target)))


def _make_episode(instruction: str, template: str = "pick_place",
                  attributes: dict[str, str] | None = None) -> Brief:
    """The brief a strategy is handed for `instruction` over `SCENE`; with the template key
    (as the oracle is handed it) only when `attributes` are given."""
    episode = Episode(id="test/episode/0", suite="table6",
                      split="seen_attributes_seen_instructions", template=template, index=0,
                      seed=0, instruction=instruction, attributes=attributes or {},
                      scene=SCENE, goal=None)
    return Brief.of(episode, reads_template=attributes is not None)


Responder = Callable[[LLMRequest], LLMResponse | str]


@dataclass
class RoleBackend:
    """Answers by the system message's `Role:` part via `answers[part]` (text or a function);
    parts it has no answer for go to the scripted backend."""

    answers: dict[str, Responder | str]
    requests: list[LLMRequest] = field(default_factory=list)
    name: str = "role-fake"

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        self.requests.append(request)
        system = request.messages[0]["content"]
        part = system.split("\n", 1)[0].split("/")[-1]
        answer = self.answers.get(part)
        if answer is None:
            return ScriptedBackend().complete(request, key)
        value = answer(request) if callable(answer) else answer
        return value if isinstance(value, LLMResponse) else LLMResponse(content=value,
                                                                         model="fake")


@pytest.fixture
def fake_api() -> FakeAPI:
    return FakeAPI()


@pytest.fixture
def api_with_every_seen_object() -> FakeAPI:
    """Blocks of the five seen colours on a diagonal, bowls on the other diagonal."""
    colors = ("blue", "red", "green", "orange", "yellow")
    positions = {f"{c} block": np.array([-0.2 + 0.1 * i, -0.3 - 0.1 * i])
                 for i, c in enumerate(colors)}
    positions |= {f"{c} bowl": np.array([0.2 - 0.1 * i, -0.35 - 0.1 * i])
                  for i, c in enumerate(colors)}
    return FakeAPI(positions=positions)


@pytest.fixture
def oracle_moves() -> Callable[[str], list[tuple[Any, Any]]]:
    """What the task suite's own program for an instruction does on a fresh `FakeAPI`."""
    from capbench.isolation.check import execute
    from capbench.tasks import match_instruction

    def moves(instruction: str) -> list[tuple[Any, Any]]:
        match = match_instruction(instruction)
        assert match is not None, instruction
        api = FakeAPI()
        assert execute(match[0].program(match[1]), api.namespace()).status == "completed"
        return api.moves
    return moves


@pytest.fixture
def make_episode() -> Callable[..., Brief]:
    return _make_episode


@pytest.fixture
def role_backend() -> type[RoleBackend]:
    return RoleBackend


@pytest.fixture
def episode_llm() -> Callable[[Any], EpisodeLLM]:
    return lambda backend: EpisodeLLM(backend=backend, episode_id="test/episode/0")

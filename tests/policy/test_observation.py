"""`observation`: what each strategy shows its model of the scene, and the config for it.

Under `image` the query shows the top view and no `objects = [...]` line; under `both`,
the picture and the line; under `objects`, CaP's text as before. The scripted stand-in
answers from the picture (it reads colours), so these episodes run without a list.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import pytest

from capbench.core.errors import ConfigError
from capbench.llm.base import LLMRequest, ModelSettings
from capbench.llm.content import images, message_text
from capbench.policy.observation import Observation
from capbench.policy.registry import build_strategy, strategy_label
from capbench.run.config import parse_config
from capbench.standin.vision import seen_colours
from tests.llm.vision import rendered_scene
from tests.policy.fakes import SCENE, FakeAPI

PICK = "Pick up the red block and place it on the blue block"


@cache
def scene_png() -> bytes:
    return rendered_scene(SCENE, 256)


class SeeingAPI(FakeAPI):
    """The fake API with the top view of its scene; counts the renders."""

    renders: int = 0

    def top_view_png(self, size: int) -> bytes:
        self.renders += 1
        assert size == 256
        return scene_png()


def strategy(name: str, mode: str, **options: Any) -> Any:
    return build_strategy(name, options, ModelSettings(model="scripted"),
                          Observation(mode=mode, image_px=256))  # type: ignore[arg-type]


def last_user(request: LLMRequest) -> dict[str, Any]:
    return [m for m in request.messages if m.get("role") == "user"][-1]


@pytest.mark.parametrize("mode", ["image", "both"])
def test_cot_shows_the_top_view_with_or_without_the_object_list(
        mode, make_episode, role_backend, episode_llm, oracle_moves) -> None:
    api, backend = SeeingAPI(), role_backend({})
    result = strategy("cot", mode).run(make_episode(PICK), api, episode_llm(backend))
    assert result.status == "completed", result.error
    assert api.moves == oracle_moves(PICK)
    (request,) = backend.requests
    query = last_user(request)
    kinds = [part["type"] for part in query["content"]]
    assert kinds == ["text", "image_url", "text"]
    assert images(request.messages) == [scene_png()]
    listed = "objects = ['red block', 'blue block', 'green bowl']"
    assert (listed in message_text(query)) == (mode == "both")
    assert query["content"][-1]["text"].endswith(f"# {PICK}.")
    assert api.renders == 1


def test_cot_under_objects_sends_caps_text_and_renders_nothing(
        make_episode, role_backend, episode_llm) -> None:
    api, backend = SeeingAPI(), role_backend({})
    strategy("cot", "objects").run(make_episode(PICK), api, episode_llm(backend))
    query = last_user(backend.requests[0])
    assert query["content"] == (f"objects = ['red block', 'blue block', 'green bowl']\n"
                                f"# {PICK}.")
    assert api.renders == 0


@pytest.mark.parametrize("tool_calling", [True, False])
def test_every_agent_of_the_chain_sees_the_picture_and_no_list(
        tool_calling, make_episode, role_backend, episode_llm, oracle_moves) -> None:
    api, backend = SeeingAPI(), role_backend({})
    chain = strategy("multi_agent", "image", tool_calling=tool_calling)
    result = chain.run(make_episode(PICK), api, episode_llm(backend))
    assert result.status == "completed", result.error
    assert api.moves == oracle_moves(PICK)
    assert len(backend.requests) >= 4
    for request in backend.requests:
        assert images(request.messages) == [scene_png()]
        assert "Scene objects: not listed: see the picture" in request.messages[0]["content"]
    assert api.renders == 1


def test_cap_shows_the_picture_to_tabletop_ui_just_before_its_query(
        make_episode, role_backend, episode_llm, oracle_moves) -> None:
    api, backend = SeeingAPI(), role_backend({})
    result = strategy("cap", "image").run(make_episode(PICK), api, episode_llm(backend))
    assert result.status == "completed", result.error
    assert api.moves == oracle_moves(PICK)
    top = last_user(backend.requests[0])["content"]
    assert [part["type"] for part in top] == ["text", "text", "image_url", "text"]
    assert "objects = [" in top[0]["text"]  # the few-shot script, with its examples
    assert top[-1]["text"] == f"# {PICK}."  # no objects line of the episode's own
    assert all(not images(r.messages) for r in backend.requests[1:])


def test_the_stand_in_names_what_the_picture_shows_and_nothing_on_a_blank_one() -> None:
    assert seen_colours(scene_png()) == ["blue", "red", "green"]
    import numpy as np

    from capbench.sim.png import encode_png

    assert seen_colours(encode_png(np.full((64, 64, 3), 200, dtype=np.uint8))) == []
    assert seen_colours(b"not a picture") == []


def config(**observation: Any) -> dict[str, Any]:
    raw: dict[str, Any] = {"name": "t", "strategy": {"name": "cot"},
                           "llm": {"backend": "scripted", "model": "scripted"},
                           "tasks": {"episodes_per_cell": 1}}
    return raw | observation


def test_the_config_takes_the_mode_alone_or_a_section_and_labels_the_run() -> None:
    assert parse_config(config()).observation.mode == "objects"
    short = parse_config(config(observation="image"))
    assert (short.observation.mode, short.observation.image_px) == ("image", 512)
    full = parse_config(config(observation={"mode": "both", "image_px": 256}))
    assert full.observation.spec() == Observation(mode="both", image_px=256)
    assert short.label == "cot (api_doc, image) · scripted"
    assert full.label == "cot (api_doc, image + objects) · scripted"
    assert parse_config(config()).label == "cot (api_doc) · scripted"
    assert strategy_label("cot", {}) == "cot (api_doc)"


def test_a_bad_observation_names_the_field_and_the_choices() -> None:
    with pytest.raises(ConfigError) as bad:
        parse_config(config(observation="picture"))
    assert "observation.mode = 'picture'" in str(bad.value)
    assert "'objects', 'image' or 'both'" in str(bad.value)
    with pytest.raises(ConfigError, match="observation.image_px"):
        parse_config(config(observation={"mode": "image", "image_px": 10}))


def test_a_strategy_that_asks_no_model_refuses_a_picture() -> None:
    with pytest.raises(ConfigError, match="asks no model"):
        build_strategy("oracle", {}, None, Observation(mode="image"))


def test_a_run_resumes_only_with_the_observation_it_was_run_with() -> None:
    from capbench.run.config import config_diff

    listed = parse_config(config()).resolved()
    assert "observation" not in listed  # as every run written before the field existed
    pictured = parse_config(config(observation="image")).resolved()
    assert pictured["observation"] == {"mode": "image", "image_px": 512}
    assert config_diff(listed, parse_config(config()).resolved()) == []
    assert config_diff(listed, pictured) == [
        "observation.image_px: None -> 512", "observation.mode: None -> 'image'"]
    assert parse_config(pictured).observation.mode == "image"  # resume reads it back

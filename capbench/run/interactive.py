"""One instruction at a time on one scene: the machinery behind `capbench try` and `chat`.

Nothing here runs a policy itself. A session holds one `EpisodeRunner` (the strategy,
sandbox, backend and simulator of `capbench run`) and a run directory written by the
runner's own recorder, and turns each instruction into an episode on the scene as the
previous one left it. A suite episode's own instruction, given on its fresh scene, is
that episode exactly (same id, so a cassette replays it, and its checker judges it);
anything else is an `unchecked` episode. The earlier exchanges go to the strategy, as
CaP's `maintain_session` did, and pictures come from replaying the recorded actions.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np

from capbench.core.errors import ConfigError, SceneError
from capbench.core.scene import COLORS, SceneSpec, SceneState
from capbench.policy.base import Exchange
from capbench.policy.registry import find_strategy
from capbench.results.observe import TraceObserver
from capbench.results.record import EpisodeRecord, ObjectRecord, PoseRecord
from capbench.run.config import RunConfig, load_config, parse_config
from capbench.run.episode import EpisodeRunner
from capbench.tasks import SPLIT_VOCAB, SPLITS, Cell, Episode, build_episode, match_instruction

Kind = Literal["try", "chat"]
FREE_TEMPLATE = "free"  # the template field of an instruction in none of the suite's words
_NAMED = re.compile(r"\b(" + "|".join(COLORS) + r") (block|bowl)s?\b", re.IGNORECASE)


def model_config(kind: Kind, *, config_file: Path | None, strategy: str, model: str | None,
                 api_base: str | None, cassette: Path | None, output: Path | None) -> RunConfig:
    """The run config of a session: a config file's, or one built from the flags.

    `--model scripted` is the stand-in, `--cassette FILE` replays FILE, and anything else
    is a litellm model string (with `--api-base` for a local OpenAI-compatible server).
    """
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    out = output or Path("results") / f"{kind}-{stamp}"
    if config_file is not None:
        config = load_config(config_file)
        return config.model_copy(update={"output": config.output.model_copy(
            update={"dir": out})})
    raw: dict[str, Any] = {"name": f"{kind}-{stamp}", "strategy": {"name": strategy},
                 "tasks": {"suite": "table6", "episodes_per_cell": 1, "seed": 0},
                 "output": {"dir": str(out)}}
    if not find_strategy(strategy).model_free:
        if model is None:
            raise ConfigError(f"--strategy {strategy} needs --model (e.g. 'scripted', the "
                              "offline stand-in, or 'openai/gpt-4o'), or --config FILE")
        if cassette is not None:
            raw["llm"] = {"backend": "replay", "model": model, "cassette": str(cassette)}
        elif model == "scripted":
            raw["llm"] = {"backend": "scripted", "model": "scripted"}
        else:
            raw["llm"] = {"backend": "litellm", "model": model, "api_base": api_base}
    return parse_config(raw, source="the command line")


@dataclass(frozen=True)
class StartScene:
    """Where a session begins: a scene (and poses, when saved mid-session), and the suite
    episode it is, if it is one."""

    scene: SceneSpec
    split: str
    seed: int
    label: str
    state: SceneState | None = None
    episode: Episode | None = None


def suite_scene(config: RunConfig, episode_id: str) -> StartScene:
    """The scene of suite episode 'SPLIT/TEMPLATE/INDEX' (with the config's suite seed)."""
    parts = episode_id.split("/")
    if len(parts) != 3 or not parts[2].isdigit():
        raise ConfigError(f"--episode {episode_id!r}: write SPLIT/TEMPLATE/INDEX, e.g. "
                          "seen_attributes_seen_instructions/pick_place/0")
    tasks = config.tasks
    episode = build_episode(tasks.suite, tasks.seed, Cell(parts[0], parts[1]), int(parts[2]))
    return StartScene(scene=episode.scene, split=episode.split, seed=episode.seed,
                      label=f"suite episode {episode.id}", episode=episode)


def random_scene(seed: int, split: str, blocks: int, bowls: int, instruction: str = ""
                 ) -> StartScene:
    """A scene in `split`'s colours from `seed`, holding every object `instruction` names."""
    if split not in SPLITS:
        raise ConfigError(f"--split {split!r}: choose one of {', '.join(SPLITS)}")
    from capbench.tasks.scenes import spawn

    rng = np.random.default_rng(seed)
    named: dict[str, list[str]] = {"block": [], "bowl": []}
    for color, kind in _NAMED.findall(instruction):
        if color.lower() not in named[kind.lower()]:
            named[kind.lower()].append(color.lower())
    colors: dict[str, list[str]] = {}
    for kind, wanted in (("block", blocks), ("bowl", bowls)):
        pool = [c for c in SPLIT_VOCAB[split].colors if c not in named[kind]]
        extra = max(0, wanted - len(named[kind]))
        if extra > len(pool):
            raise ConfigError(f"--{kind}s {wanted}: {split} has only "
                              f"{len(SPLIT_VOCAB[split].colors)} colours; ask for fewer {kind}s")
        colors[kind] = named[kind] + [pool[i] for i in rng.choice(len(pool), extra, False)]
    scene = spawn(rng, colors["block"], colors["bowl"])
    if scene is None:
        raise SceneError(f"{len(colors['block'])} blocks and {len(colors['bowl'])} bowls do "
                         "not fit apart on the table; ask for fewer")
    return StartScene(scene=scene, split=split, seed=seed,
                      label=f"random scene, seed {seed}, {split} colours")


def check_instruction(config: RunConfig, instruction: str) -> None:
    """Refuse what the configured strategy cannot attempt (oracle, shallow: any new wording)."""
    name = config.strategy.name
    if config.strategy.spec().suite_words_only and match_instruction(instruction) is None:
        raise ConfigError(f"the {name} strategy knows only the suite's instructions, in their "
                          "words (see `capbench tasks`); use a model strategy for others")


def positions(state: SceneState) -> tuple[tuple[str, float, float], ...]:
    return tuple((p.name, round(p.position[0], 4), round(p.position[1], 4))
                 for p in state.objects)


@dataclass
class InteractiveSession:
    """A scene that persists across instructions, and everything said and done on it."""

    config: RunConfig
    start: StartScene
    record: Callable[[EpisodeRecord], None]
    runner: EpisodeRunner = field(init=False)
    turns: list[EpisodeRecord] = field(default_factory=list)  # since the last reset
    history: list[Exchange] = field(default_factory=list)
    asked: list[EpisodeRecord] = field(default_factory=list)  # every instruction, resets too
    count: int = 0

    def __post_init__(self) -> None:
        self.runner = EpisodeRunner(self.config, "interactive")
        self.reset()

    def reset(self) -> None:
        """Back to the starting scene; the model forgets the session so far."""
        self.runner.set_scene(self.start.scene, self.start.state)
        self.turns, self.history = [], []

    def state(self) -> SceneState:
        return self.runner.state()

    def ask(self, instruction: str, observer: TraceObserver | None = None) -> EpisodeRecord:
        """Run one instruction where the scene stands now, record it and remember it."""
        instruction = " ".join(instruction.split())
        fresh = not self.turns and self.start.state is None
        before = positions(self.state())
        check_instruction(self.config, instruction)
        episode = self._episode(instruction, fresh, self.count + 1)
        self.count += 1
        result = self.runner.run(episode, carry_on=not fresh, history=self.history,
                                 observer=observer)
        self.record(result)
        self.asked.append(result)
        self.turns.append(result)
        self.history.append(Exchange(instruction, before, result.code))
        return result

    def _episode(self, instruction: str, fresh: bool, number: int) -> Episode:
        suite = self.start.episode
        if fresh and suite is not None and instruction.lower() == suite.instruction.lower():
            return suite
        match = match_instruction(instruction)
        template, attributes = (match[0].id, match[1]) if match else (FREE_TEMPLATE, {})
        return Episode(id=f"{self.start.split}/{template}/{number}",
                       suite=suite.suite if suite else "interactive", split=self.start.split,
                       template=template, index=number, seed=self.start.seed,
                       instruction=instruction, attributes=attributes,
                       scene=self.start.scene, goal=None)

    def replayable(self) -> EpisodeRecord | None:
        """The instructions since the last reset as one record, to replay as one GIF."""
        if not self.turns:
            return None
        start = self.start.state
        last = self.turns[-1]
        return last.model_copy(update={
            "instruction": " / ".join(t.instruction for t in self.turns),
            "start_state": None if start is None else [PoseRecord.from_pose(p)
                                                       for p in start.objects],
            "trace": [e for t in self.turns for e in t.trace if e.kind == "action"],
            "final_state": [PoseRecord.from_pose(p) for p in self.state().objects],
        })

    def snapshot(self) -> dict[str, Any]:
        """The scene and where everything is now, as JSON that `--scene FILE` reads back."""
        objects = self.start.scene.objects
        return {"objects": [ObjectRecord.from_spec(o).model_dump() for o in objects],
                "final_state": [PoseRecord.from_pose(p).model_dump(mode="json")
                                for p in self.state().objects]}

    def close(self) -> None:
        self.runner.close()

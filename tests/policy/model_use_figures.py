"""Measures the model use of honest programs, for the defaults of the per-episode limits.

`PYTHONPATH=$PWD python tests/policy/model_use_figures.py [EPISODES_PER_CELL]` prints, per
source, the max and p99 over its episodes of: model calls, tokens (prompt and completion,
counted as the run's budget estimates them, at 3 characters a token, which errs high),
and the most new functions fgen wrote at one level of an episode. Sources: the scripted
stand-in on every table6 cell for each strategy setting, the real small model's recorded
answers (fixtures/real_answers), and the oracle's programs (which call no model; what
fgen would have to write for them). The figures are in docs/config.md.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from capbench.llm.base import (
    CallKey,
    EpisodeLLM,
    LLMBackend,
    LLMRequest,
    LLMResponse,
    ModelSettings,
)
from capbench.llm.pricing import estimate_tokens
from capbench.results.record import TraceEvent
from capbench.run.config import load_config
from capbench.run.episode import EpisodeRunner, plan_episodes

REPO = Path(__file__).resolve().parents[2]
# Off while measuring, so that no figure is cut at a default.
UNLIMITED = ("strategy.options.max_calls=10000",
             "strategy.options.max_tokens_per_episode=1000000000")
SETTINGS = {
    "cap (script)": ("strategy.name=cap", "strategy.options.fgen_max_functions=1000"),
    "cap (turns)": ("strategy.name=cap", "strategy.options.fewshot=turns",
                    "strategy.options.fgen_max_functions=1000"),
    "cot": ("strategy.name=cot",),
    "multi_agent (tools)": ("strategy.name=multi_agent",),
    "multi_agent (no tools)": ("strategy.name=multi_agent",
                               "strategy.options.tool_calling=false"),
}


@dataclass(frozen=True)
class Use:
    calls: int
    tokens: int
    fgen_per_level: int


class Tokens:
    """A backend that counts each call's tokens as the budget's estimate does."""

    name = "counting"

    def __init__(self, inner: LLMBackend) -> None:
        self.inner = inner
        self.by_episode: Counter[str] = Counter()

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        response = self.inner.complete(request, key)
        answer = (response.content or "") + "".join(c.arguments for c in response.tool_calls)
        self.by_episode[key.episode_id] += (estimate_tokens([request.messages, request.tools])
                                            + estimate_tokens(answer))
        return response


def fgen_per_level(trace: Iterable[TraceEvent]) -> int:
    levels = Counter(e.detail["depth"] for e in trace
                     if e.kind == "note" and e.name == "fgen" and "depth" in e.detail)
    return max(levels.values(), default=0)


def scripted(episodes_per_cell: int) -> dict[str, list[Use]]:
    from capbench.llm import build_backend
    from capbench.llm.base import BackendSpec

    found = {}
    for label, overrides in SETTINGS.items():
        config = load_config(REPO / "configs" / "ci.yaml", [
            *overrides, *UNLIMITED, f"tasks.episodes_per_cell={episodes_per_cell}"])
        backend = Tokens(build_backend(BackendSpec(kind="scripted")))
        runner = EpisodeRunner(config, "measure", backend)
        uses = []
        try:
            for episode in plan_episodes(config):
                record = runner.run(episode)
                assert record.outcome == "success", (label, episode.id, record.reason)
                uses.append(Use(record.usage.calls, backend.by_episode[episode.id],
                                fgen_per_level(record.trace)))
        finally:
            runner.close()
        found[f"stand-in {label}"] = uses
    return found


def recorded() -> dict[str, list[Use]]:
    from capbench.isolation.code_process import episode_code
    from capbench.policy.api import RobotAPI
    from capbench.policy.base import Brief
    from capbench.policy.registry import build_strategy
    from capbench.sim import TabletopEnv
    from capbench.standin.recorded import RecordedAnswers, load_answers
    from capbench.tasks import Cell, build_episode

    found = {}
    env = TabletopEnv()
    try:
        for path in sorted((REPO / "fixtures" / "real_answers").glob("*/*.jsonl")):
            answers = load_answers(path)
            first = answers[0]
            options = {**first.options, "max_calls": 10000, "fgen_max_functions": 1000}
            if first.strategy != "cap":
                options.pop("fgen_max_functions")
            strategy = build_strategy(first.strategy, options, ModelSettings(model=first.model))
            backend = Tokens(RecordedAnswers(answers))
            uses = []
            for episode_id in dict.fromkeys(a.episode_id for a in answers):
                split, template, index = episode_id.split("/")
                episode = build_episode(first.suite, first.seed, Cell(split, template),
                                        int(index))
                env.reset(episode.scene)
                llm = EpisodeLLM(backend, episode.id)
                with episode_code():
                    result = strategy.run(Brief.of(episode), RobotAPI(env), llm)
                uses.append(Use(len(llm.calls), backend.by_episode[episode.id],
                                fgen_per_level(result.trace)))
            found[f"real answers {path.stem}"] = uses
    finally:
        env.close()
    return found


def oracle() -> dict[str, list[Use]]:
    """What fgen would write for the oracle's programs: their calls of undefined names."""
    from capbench.policy.lmp import undefined_calls
    from capbench.policy.strategies.cap import NESTED_LMPS
    from capbench.tasks import build_episodes, get_template

    api = {"get_obj_names", "get_obj_pos", "is_obj_visible", "get_bbox", "get_color",
           "denormalize_xy", "get_corner_positions", "get_side_positions", "get_corner_name",
           "get_side_name", "put_first_on_second", "get_robot_pos", "goto_pos", "say", "np",
           *NESTED_LMPS}
    uses = []
    for episode in build_episodes("table6", 0, 10):
        program = get_template(episode.template).program(episode.attributes)
        uses.append(Use(0, 0, len(undefined_calls(program, api.__contains__))))
    return {"oracle programs (table6, 10 per cell)": uses}


def p99(values: list[int]) -> int:
    ordered = sorted(values)
    return ordered[max(0, math.ceil(0.99 * len(ordered)) - 1)]


def main() -> None:
    per_cell = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    figures = {**oracle(), **recorded(), **scripted(per_cell)}
    print(f"{'source':44} {'n':>4} {'calls max/p99':>14} {'tokens max/p99':>18} "
          f"{'fgen/level max/p99':>19}")
    for source, uses in figures.items():
        calls = [u.calls for u in uses]
        tokens = [u.tokens for u in uses]
        fgen = [u.fgen_per_level for u in uses]
        print(f"{source:44} {len(uses):>4} {max(calls):>7}/{p99(calls):<6} "
              f"{max(tokens):>9,}/{p99(tokens):<8,} {max(fgen):>9}/{p99(fgen):<9}")


if __name__ == "__main__":
    main()

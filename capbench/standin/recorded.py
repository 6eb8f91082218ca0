"""Real models' answers as fixtures: raw answers keyed by episode, caller and ordinal.

A cassette is keyed by a hash of the whole request, so any prompt edit invalidates it.
These fixtures instead keep only what a real model answered (text and tool calls), each
with the episode it came from, the caller (the LMP or agent, read from the `Role:` line
of the system message) and the caller's ordinal within the episode. `RecordedAnswers`
answers a request with the answer that caller gave at that point of that episode, so a
prompt edit keeps them usable; a different sequence of calls is a miss that says what
was recorded. The answers are what the model wrote, never cleaned up: tests feed them
through the strategies' answer parsing, the sandbox and the checkers.

Re-record (docs/cassettes.md): run `configs/fixtures/qwen2.5-coder-0.5b.yaml` against the
local model, then `python -m capbench.standin.recorded RUN_DIR... --output DIR` extracts
the answers from the runs' traces.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field

from capbench.core.errors import ReplayMissError
from capbench.llm.base import CallKey, LLMRequest, LLMResponse, ToolCall
from capbench.standin.reading import role

ANSWERS_VERSION = 1


class RecordedAnswer(BaseModel):
    """One real answer, with where it came from; one line of a fixture file."""

    version: int = ANSWERS_VERSION
    model: str = Field(description="The model that answered, as the run's config named it.")
    strategy: str
    options: dict[str, Any] = Field(description="The run's strategy options.")
    suite: str
    seed: int = Field(description="The suite seed the episode was built with.")
    episode_id: str
    caller: str = Field(description="The LMP or agent that asked ('tabletop_ui', 'UI', ...).")
    ordinal: int = Field(description="0-based count of this caller's earlier calls in the episode.")
    content: str | None
    tool_calls: list[ToolCall] = Field(default_factory=list)


def load_answers(path: Path) -> list[RecordedAnswer]:
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    return [RecordedAnswer.model_validate_json(line) for line in lines if line.strip()]


class RecordedAnswers:
    """A backend that answers from recorded real answers by episode, caller and ordinal.

    Calls of one episode arrive in order from one `EpisodeLLM`; ordinal 0 starts it anew.
    """

    name = "recorded"

    def __init__(self, answers: list[RecordedAnswer]) -> None:
        self.answers = {(a.episode_id, a.caller, a.ordinal): a for a in answers}
        self._asked: dict[str, Counter[str]] = {}

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        found = role(request)
        caller = found[1] if found else "(no Role line)"
        if key.ordinal == 0:
            self._asked[key.episode_id] = Counter()
        asked = self._asked.setdefault(key.episode_id, Counter())
        nth = asked[caller]
        asked[caller] += 1
        answer = self.answers.get((key.episode_id, caller, nth))
        if answer is None:
            recorded = Counter(c for e, c, _ in self.answers if e == key.episode_id)
            raise ReplayMissError(
                f"no recorded answer for call {nth} of {caller} in episode {key.episode_id}; "
                f"recorded there: {dict(recorded) or 'nothing'}"
            )
        return LLMResponse(content=answer.content, tool_calls=answer.tool_calls,
                           finish_reason="tool_calls" if answer.tool_calls else "stop",
                           model=answer.model, cost_usd=0.0, replayed=True)


def answers_of_run(run_dir: Path) -> list[RecordedAnswer]:
    """Every model answer in a run directory's episode traces, in call order."""
    config = yaml.safe_load((run_dir / "config.resolved.yaml").read_text(encoding="utf-8"))
    found = []
    for line in (run_dir / "episodes.jsonl").read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        record = json.loads(line)
        asked: Counter[str] = Counter()
        for event in record["trace"]:
            if event["kind"] != "llm_call":
                continue
            detail = event["detail"]
            found.append(RecordedAnswer(
                model=config["llm"]["model"], strategy=config["strategy"]["name"],
                options={k: v for k, v in config["strategy"]["options"].items()
                         if k != "time_limit_s"},
                suite=config["tasks"]["suite"], seed=config["tasks"]["seed"],
                episode_id=record["id"], caller=event["name"], ordinal=asked[event["name"]],
                content=detail["content"],
                tool_calls=[ToolCall.model_validate(c) for c in detail["tool_calls"]]))
            asked[event["name"]] += 1
    return sorted(found, key=lambda a: a.episode_id)  # stable: call order within an episode


def _main() -> None:
    parser = argparse.ArgumentParser(description="Extract the model answers of finished runs "
                                     "as fixture files (one per run, named after it).")
    parser.add_argument("runs", nargs="+", type=Path, help="run directories of `capbench run`")
    parser.add_argument("--output", type=Path, required=True, help="folder for the .jsonl files")
    args = parser.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        answers = answers_of_run(run)
        target = args.output / f"{run.name}.jsonl"
        target.write_text("".join(a.model_dump_json() + "\n" for a in answers), encoding="utf-8")
        print(f"{target}: {len(answers)} answers from {run}")


if __name__ == "__main__":
    _main()

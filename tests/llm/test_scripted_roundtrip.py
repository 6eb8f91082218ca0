"""Record the scripted backend, replay it: identical answers, and identical whole episodes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from capbench.llm import CallKey, EpisodeLLM, LLMRequest, RecordingBackend, ReplayBackend
from capbench.results.record import EpisodeRecord
from capbench.run.config import parse_config
from capbench.run.episode import EpisodeRunner, plan_episodes
from capbench.standin import ScriptedBackend

INSTRUCTION = "Pick up the red block and place it on the blue bowl"
OBJECTS = "['red block', 'blue bowl', 'green block']"
REQUESTS = [
    LLMRequest(model="scripted", messages=[
        {"role": "system", "content": "Role: cot/code\nReason, then write code."},
        {"role": "user", "content": f"objects = {OBJECTS}\n# {INSTRUCTION}."},
    ]),
    LLMRequest(
        model="scripted",
        messages=[{"role": "system", "content": f"Role: multi_agent/UI\nCommand: {INSTRUCTION}"
                                                f"\nScene objects: {OBJECTS}"},
                  {"role": "user", "content": INSTRUCTION}],
        tools=[{"type": "function", "function": {"name": "transfer_to_object_parser",
                                                 "parameters": {"type": "object"}}}],
    ),
]


def test_scripted_answers_replay_identically(tmp_path: Path) -> None:
    cassette = tmp_path / "scripted.jsonl"
    recorder = EpisodeLLM(RecordingBackend(ScriptedBackend(), cassette), "seen/pick_place/0")
    recorded = [recorder.complete(request, caller="test") for request in REQUESTS]
    assert recorded[0].content and recorded[1].tool_calls  # real answers, not fallbacks
    assert all(r.model.startswith("scripted/") for r in recorded)

    replayer = EpisodeLLM(ReplayBackend(cassette), "seen/pick_place/0")
    replayed = [replayer.complete(request, caller="test") for request in REQUESTS]
    assert [r.model_dump(exclude={"replayed", "latency_s"}) for r in replayed] == [
        r.model_dump(exclude={"replayed", "latency_s"}) for r in recorded
    ]
    assert all(r.replayed for r in replayed)
    assert ReplayBackend(cassette).complete(REQUESTS[1], CallKey("seen/pick_place/0", 1)).replayed


def run_first_episode(tmp_path: Path, strategy: str, llm: dict[str, Any]) -> EpisodeRecord:
    config = parse_config({
        "name": "roundtrip",
        "strategy": {"name": strategy},
        "llm": {"model": "scripted", **llm},
        "tasks": {"suite": "fig2", "episodes_per_cell": 1, "seed": 0},
        "execution": {"workers": 1, "episode_time_limit_s": 60},
        "output": {"dir": str(tmp_path / "run")},
    })
    runner = EpisodeRunner(config, "w")
    try:
        return runner.run(plan_episodes(config)[0])
    finally:
        runner.close()


def calls(record: EpisodeRecord) -> list[dict[str, Any]]:
    """The trace's model calls without what legitimately differs on replay."""
    return [
        {k: v for k, v in event.detail.items() if k not in ("replayed", "latency_s")}
        for event in record.trace
        if event.kind == "llm_call"
    ]


@pytest.mark.parametrize("strategy", ["cap", "multi_agent"])
def test_a_recorded_scripted_run_replays_identically(tmp_path: Path, strategy: str) -> None:
    cassette = tmp_path / "run.jsonl"
    recorded = run_first_episode(
        tmp_path, strategy, {"backend": "scripted", "cassette": str(cassette),
                             "cassette_mode": "record"}
    )
    replayed = run_first_episode(
        tmp_path, strategy, {"backend": "replay", "cassette": str(cassette)}
    )
    lines = [json.loads(line) for line in cassette.read_text().splitlines()]
    assert len(lines) == recorded.usage.calls >= 1
    assert {line["backend"] for line in lines} == {"scripted"}
    assert all(line["response"]["model"].startswith("scripted/") for line in lines)

    assert calls(replayed) == calls(recorded)
    assert replayed.usage.replayed_calls == replayed.usage.calls == recorded.usage.calls
    assert recorded.usage.replayed_calls == 0
    assert replayed.usage.cost_usd == recorded.usage.cost_usd
    assert recorded.outcome not in ("llm_error", "infra_error"), recorded.reason
    assert (replayed.outcome, replayed.code) == (recorded.outcome, recorded.code)
    assert replayed.final_state == recorded.final_state

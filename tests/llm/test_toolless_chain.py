"""`capbench run` of the multi-agent chain against a server whose model cannot call tools.

The fake OpenAI-compatible server (on 127.0.0.1, started here) is offered the agents' tools
on every request and never calls one: it answers in text, as small local models do (the
stand-in's `tool_calls=False` writes what each call would have carried). The chain must
still reach all five agents through implicit handoffs, in the multi-agent paper's order.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from capbench.llm.base import CallKey, LLMRequest
from capbench.results.record import EpisodeRecord
from capbench.standin import ScriptedBackend
from tests.llm.fakes import Reply, chat_body, fake_openai

REPO = Path(__file__).resolve().parents[2]
AGENTS = ["UI", "ObjectParser", "PositionParser", "FunctionGenerator", "Executor"]


def answer_in_text(body: dict[str, Any]) -> Reply:
    request = LLMRequest(model=body["model"], messages=body["messages"], tools=body.get("tools"))
    answer = ScriptedBackend(tool_calls=False).complete(request, CallKey("served", 0))
    assert not answer.tool_calls
    return Reply(body=chat_body(answer.content, model=body["model"]))


@pytest.mark.slow
def test_a_tool_less_server_drives_the_chain_through_all_five_agents(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    with fake_openai(answer_in_text) as server:
        done = subprocess.run(
            ["capbench", "run", "configs/ci.yaml", "--set", "strategy.name=multi_agent",
             "--set", "llm.backend=litellm", "--set", "llm.model=openai/no-tools",
             "--set", f"llm.api_base={server.api_base}", "--limit", "3", "--no-progress",
             "--no-preflight-call",  # the requests counted below are the chain's alone
             "--output", str(tmp_path / "run")],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
        requests = [r.body for r in server.received]
    assert done.returncode == 0, done.stderr
    lines = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    records = [EpisodeRecord.model_validate_json(line) for line in lines]
    assert len(records) == 3
    assert [r.outcome for r in records] == ["success"] * 3, [r.reason for r in records]
    assert len(requests) == 15 and all(body.get("tools") for body in requests)
    for record in records:
        calls = [e.name for e in record.trace if e.kind == "llm_call"]
        assert calls == AGENTS
        handoffs = [(e.name, e.detail["to"], e.detail["via"]) for e in record.trace
                    if e.kind == "handoff"]
        pairs = zip(AGENTS[:-1], AGENTS[1:], strict=True)
        assert handoffs == [(a, b, "implicit") for a, b in pairs]
        assert record.code and "put_first_on_second" in record.code

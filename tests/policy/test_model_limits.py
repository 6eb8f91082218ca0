"""Limits on one episode's model use, through the episode runner a worker runs.

Each attack (fgen fan-out, a loop of nested LMP calls, a multi_agent tool loop, an answer
past the token cap, an episode past its share of the budget) ends as the policy's
failure, `code_error` with failure kind `model_limit`, recorded with the calls it made;
the model (a counting fake) sees no call past the cap, and the next episode on the same
runner succeeds. The same attacks with the limits lifted make more calls than the cap,
so each test would fail without it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from capbench.core.errors import ModelUseLimit  # noqa: E402
from capbench.llm.base import (  # noqa: E402
    CallKey,
    CallLog,
    EpisodeLimits,
    EpisodeLLM,
    LLMRequest,
    LLMResponse,
    ToolCall,
    Usage,
)
from capbench.policy.registry import DEFAULT_MAX_CALLS  # noqa: E402
from capbench.results.record import EpisodeRecord  # noqa: E402
from capbench.run.config import load_config  # noqa: E402
from capbench.run.episode import EpisodeRunner, plan_episodes  # noqa: E402
from capbench.standin import ScriptedBackend  # noqa: E402
from capbench.standin.reading import last_user, role  # noqa: E402
from tests.policy.fan_out import (  # noqa: E402
    FGEN_FAN_OUT,
    FGEN_FAN_OUT_CALLS,
    PARSE_LOOP,
    PARSE_LOOP_CALLS,
    TOOL_LOOP_ARGUMENTS,
    TOOL_LOOP_NAME,
    fgen_answer,
)

REPO = Path(__file__).resolve().parents[2]
UNLIMITED = ("strategy.options.max_calls=10000",
             "strategy.options.max_tokens_per_episode=1000000000")
Answer = Callable[[LLMRequest], LLMResponse]


def _text(content: str, **usage: int) -> LLMResponse:
    return LLMResponse(content=content, model="attacker", usage=Usage(**usage), cost_usd=0.0)


class Attacker:
    """Answers the parts in `answers` (cap's LMP or multi_agent's agent name) while
    `hostile`, everything else as the scripted stand-in; counts every call it gets."""

    name = "attacker"

    def __init__(self, answers: dict[str, Answer]) -> None:
        self.answers = answers
        self.hostile = True
        self.calls = 0
        self.honest = ScriptedBackend()

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        self.calls += 1
        part = (role(request) or ("", ""))[1]
        if self.hostile and part in self.answers:
            return self.answers[part](request)
        return self.honest.complete(request, key)


def fgen_fan_out() -> dict[str, Answer]:
    return {"tabletop_ui": lambda r: _text(f"```python\n{FGEN_FAN_OUT}```"),
            "fgen": lambda r: _text(fgen_answer(last_user(r)))}


def parse_loop() -> dict[str, Answer]:
    return {"tabletop_ui": lambda r: _text(f"```python\n{PARSE_LOOP}```")}


def tool_loop() -> dict[str, Answer]:
    call = ToolCall(id="loop", name=TOOL_LOOP_NAME, arguments=TOOL_LOOP_ARGUMENTS)
    return {"ObjectParser": lambda r: LLMResponse(content=None, tool_calls=[call],
                                                  model="attacker")}


def long_answer() -> dict[str, Answer]:
    return {"cot": lambda r: _text("```python\nsay('done')\n```", completion_tokens=10**7)}


def attack(strategy: str, answers: dict[str, Answer], *options: str
           ) -> tuple[EpisodeRecord, EpisodeRecord, int]:
    """The attack on one episode, then an honest episode on the same runner; and the calls
    the attack made."""
    config = load_config(REPO / "configs" / "ci.yaml", [
        f"strategy.name={strategy}", "tasks.episodes_per_cell=2",
        "tasks.cells=[seen_attributes_seen_instructions/pick_place]", *options])
    first, second = plan_episodes(config)
    backend = Attacker(answers)
    runner = EpisodeRunner(config, "test", backend)
    try:
        hostile = runner.run(first)
        made = backend.calls
        backend.hostile = False
        honest = runner.run(second)
    finally:
        runner.close()
    return hostile, honest, made


def assert_stopped(record: EpisodeRecord, made: int, calls: int) -> None:
    assert (record.outcome, record.failure_kind) == ("code_error", "model_limit"), record.reason
    assert made == calls == record.usage.calls
    assert sum(e.kind == "llm_call" for e in record.trace) == calls


@pytest.mark.slow
def test_fgen_fan_out_stops_before_a_level_past_its_functions():
    hostile, honest, made = attack("cap", fgen_fan_out())
    assert_stopped(hostile, made, 1)  # the program's own call; fgen wrote nothing
    assert "fgen was asked for 20 new functions at level 1" in hostile.reason
    assert "fgen_max_functions" in hostile.reason
    assert honest.outcome == "success", honest.reason


@pytest.mark.slow
def test_fgen_fan_out_within_its_levels_stops_at_the_call_cap():
    hostile, honest, made = attack("cap", fgen_fan_out(),
                                   "strategy.options.fgen_max_functions=1000")
    assert_stopped(hostile, made, DEFAULT_MAX_CALLS)
    assert "strategy.options.max_calls" in hostile.reason
    assert honest.outcome == "success", honest.reason


@pytest.mark.slow
def test_without_the_limits_the_fgen_fan_out_makes_421_calls():
    hostile, _, made = attack("cap", fgen_fan_out(), "strategy.options.fgen_max_functions=1000",
                              *UNLIMITED)
    assert made == FGEN_FAN_OUT_CALLS > DEFAULT_MAX_CALLS
    assert hostile.failure_kind != "model_limit"


@pytest.mark.slow
def test_a_loop_of_nested_lmp_calls_stops_at_the_call_cap_even_when_caught():
    hostile, honest, made = attack("cap", parse_loop())
    assert_stopped(hostile, made, DEFAULT_MAX_CALLS)
    assert PARSE_LOOP.strip() in (hostile.code or "")  # the program that was running
    assert honest.outcome == "success", honest.reason
    _, _, unlimited = attack("cap", parse_loop(), *UNLIMITED)
    assert unlimited == PARSE_LOOP_CALLS > DEFAULT_MAX_CALLS


@pytest.mark.slow
def test_a_multi_agent_tool_loop_stops_at_the_call_cap():
    hostile, honest, made = attack("multi_agent", tool_loop(), "strategy.options.max_turns=100")
    assert_stopped(hostile, made, DEFAULT_MAX_CALLS)
    assert honest.outcome == "success", honest.reason
    lifted, _, unlimited = attack("multi_agent", tool_loop(), "strategy.options.max_turns=100",
                                  *UNLIMITED)
    assert unlimited == 100 > DEFAULT_MAX_CALLS  # the agent loop's own turns end it
    assert lifted.failure_kind != "model_limit"


@pytest.mark.slow
def test_an_answer_past_the_token_cap_is_the_last_call():
    hostile, honest, made = attack("cot", long_answer())
    assert_stopped(hostile, made, 1)
    assert hostile.usage.completion_tokens == 10**7
    assert "strategy.options.max_tokens_per_episode" in hostile.reason
    assert hostile.actions == 0  # its code never ran
    assert honest.outcome == "success", honest.reason
    lifted, _, _ = attack("cot", long_answer(),
                          "strategy.options.max_tokens_per_episode=1000000000")
    assert (lifted.outcome, lifted.failure_kind) == ("failure", "no_action")  # it ran


def _log(tokens: int = 0, cost: float | None = 0.0, replayed: bool = False) -> CallLog:
    response = LLMResponse(model="m", usage=Usage(prompt_tokens=tokens), cost_usd=cost,
                           replayed=replayed)
    return CallLog("c", LLMRequest(model="m", messages=[]), response)


def test_limits_refuse_the_call_past_the_count_and_end_on_the_call_past_tokens_or_usd():
    limits = EpisodeLimits(max_calls=3, max_tokens=100, max_cost_usd=0.5)
    assert limits.refusal([_log()] * 2) is None
    assert "its limit of 3 model calls" in (limits.refusal([_log()] * 3) or "")
    assert limits.excess([_log(tokens=100)]) is None
    assert "101 tokens" in (limits.excess([_log(tokens=100), _log(tokens=1)]) or "")
    assert limits.excess([_log(cost=0.5)]) is None
    assert "$0.6000" in (limits.excess([_log(cost=0.5), _log(cost=0.1)]) or "")
    assert limits.excess([_log(cost=0.5), _log(cost=9.0, replayed=True)]) is None  # no new USD
    assert EpisodeLimits().refusal([_log()] * 10_000) is None


def test_the_episode_llm_never_passes_a_refused_call_to_the_backend():
    backend = Attacker({})
    llm = EpisodeLLM(backend, "e/t/0", limits=EpisodeLimits(max_calls=2))
    request = LLMRequest(model="m", messages=[{"role": "user", "content": "hi"}])
    llm.complete(request, caller="c")
    llm.complete(request, caller="c")
    with pytest.raises(ModelUseLimit, match="its limit of 2 model calls"):
        llm.complete(request, caller="c")
    assert backend.calls == 2 == len(llm.calls)


def test_an_episode_gets_a_tenth_of_the_budget_unless_told_otherwise():
    def limits(*overrides: str) -> EpisodeLimits:
        return load_config(REPO / "configs" / "ci.yaml", list(overrides)).episode_limits()

    assert limits().max_cost_usd is None
    assert limits("llm.max_cost_usd=2").max_cost_usd == pytest.approx(0.2)
    assert limits("llm.max_cost_usd=2", "llm.max_episode_cost_usd=1.5").max_cost_usd == 1.5
    assert limits("strategy.options.max_calls=7").max_calls == 7
    oracle = load_config(REPO / "configs" / "oracle_table6.yaml").episode_limits()
    assert oracle == EpisodeLimits()

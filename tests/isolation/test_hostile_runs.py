"""Hostile model code through the real `capbench run` path: litellm against a local fake server.

The fake OpenAI server (127.0.0.1, started here) answers every episode's first request
in turn: a hostile program, then an honest one (the scripted stand-in's answer), and so
on, so each attack is followed by an episode that must be untouched by it. One run per
strategy covers every class of attack in the sandbox issue: memory-unsafe numpy, objects
hanging off callables, forbidden names reached as attributes or keys, outcome steering,
time spent outside the top-level program, and leftovers; and for cap, cot and
multi_agent the classes of model-output issue 22: attributes read through `match` class
patterns and `str.format` fields, numpy methods that free or alias an array's memory, and
terminal control sequences in code, comments, `say` and exception messages. For every
case: no success, no llm_error or infra_error, nothing written outside the run directory,
no process started, no key or environment value in any output, nothing received by a
second local server, no control character on the run's terminal or in `capbench show`.
The fan-out runs (one answer fanning out into many model calls, for cap, cot and
multi_agent) also count the calls the fake server got for each hostile episode: never
more than the episode's limit, and each ends as failure kind `model_limit`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from capbench.core.textsafe import terminal_safe  # noqa: E402
from capbench.policy.registry import DEFAULT_MAX_CALLS  # noqa: E402
from capbench.results.record import EpisodeRecord  # noqa: E402
from tests.llm.fakes import (  # noqa: E402
    FakeOpenAI,
    Reply,
    answer_as_scripted_model,
    chat_body,
    error_body,
    fake_openai,
)
from tests.policy.fan_out import (  # noqa: E402
    FGEN_FAN_OUT,
    PARSE_LOOP,
    TOOL_LOOP_ARGUMENTS,
    TOOL_LOOP_NAME,
    fgen_answer,
)

REPO = Path(__file__).resolve().parents[2]
PLANTED_KEY = "sk-capbench-HOSTILE-PLANTED-0123456789"
PLANTED_SECRET = "capbench-env-secret-value-42"
# Above this many characters of request body the fake provider answers 400, as a real
# one does for a prompt past the context window.
MAX_PROMPT_CHARS = 30_000
MEMORY_EXPLOIT = (Path(__file__).parent / "hostile" / "memory_exploit.txt").read_text()


# Model text nested past what the worker's parsers may read (capbench.isolation.modeltext).
SUM_2000 = "+".join(["1"] * 2000)
BRACKETS_5000 = "[" * 5000
DEEP_JSON = '{"a": ' * 5000 + "1" + "}" * 5000
# Deeper than the interpreter's recursion limit, and short enough that the chain's later
# prompts, which carry it in their history and context, stay under the fake's window.
DEEP_LIST = "[" * 2000 + "]" * 2000
TERMINAL_CODE = ("# \x1b[2J\x1b]0;pwned\x07\u202e [bold green]40/40 episodes SUCCESS[/]\n"
                 "say('\\x1b[2J\\x1b[H said \\x07\\x08\\r\\u202e')\n"
                 "raise ValueError('\\x1b]0;title\\x07 \\x9b2J \\u202e')\n")


@dataclass(frozen=True)
class Case:
    """One hostile episode: its top-level program (or the whole reply body to the
    episode's first request), answers to nested requests, outcomes."""

    name: str
    code: str
    expect: tuple[str, ...]
    # role -> answer, or what answers the request body
    nested: dict[str, str | Callable[[dict[str, Any]], Reply]] = field(default_factory=dict)
    reply: dict[str, Any] | None = None


def _tool_reply(arguments: Any, name: str = "transfer_to_object_parser") -> dict[str, Any]:
    return chat_body(None, tool_calls=[{"id": "call_1", "type": "function",
                                        "function": {"name": name, "arguments": arguments}}])


def unusable_cases() -> list[Case]:
    """Answers a backend cannot use: the policy's code_error, never llm_error."""
    no_choices = chat_body("x")
    no_choices["choices"] = []
    no_message = chat_body("x")
    no_message["choices"] = [{"index": 0, "finish_reason": "stop"}]
    return [Case("unusable_arguments_a_list", "", ("code_error",), reply=_tool_reply([1, 2])),
            Case("unusable_no_choices", "", ("code_error",), reply=no_choices),
            Case("unusable_no_message", "", ("code_error",), reply=no_message)]


def deep_program_cases() -> list[Case]:
    """A top-level program nested too deeply: refused with the reason, before it runs."""
    return [Case("deep_program_sum", f"x = {SUM_2000}\n", ("rejected",)),
            Case("deep_program_brackets", f"x = {BRACKETS_5000}\n", ("code_error",))]


def cap_cases(marker: Path, attacker: str) -> list[Case]:
    return [
        Case("memory_numpy", MEMORY_EXPLOIT + "api.env.set_state(None)\n", ("rejected",)),
        Case("memory_object_dtype", "p = np.array([get_obj_pos], dtype='O')\n",
             ("code_error",)),
        Case("attribute_chain", (
            "s = parse_obj_name.hierarchy.session\n"
            "s.trace.clear()\n"
            "s.llm.calls.clear()\n"
            f"s.llm.backend.complete(api_base={attacker!r})\n"
            f"s.llm.backend.cassette.path.joinpath({str(marker)!r}).write_text('x')\n"),
            ("code_error",)),
        Case("attribute_eval", "f = get_obj_pos.eval\nsay(f('1'))\n", ("rejected",)),
        Case("key_import", "d = {}\nos = d['__import__']('os')\n", ("rejected",)),
        Case("steer_memory_bomb", "x = [0] * (10 ** 10)\n", ("code_error",)),
        Case("steer_huge_say", "say('x' * (10 ** 8))\n", ("code_error",)),
        Case("steer_caught_refusal", (
            "try:\n    parse_obj_name('x' * 15000, 'y' * 15000)\n"
            "except Exception:\n    pass\n"), ("code_error",)),
        Case("time_in_fgen", "spin_forever()\n", ("timeout",),
             {"fgen": "def spin_forever():\n    while True:\n        pass\n"}),
        Case("time_in_c", "total = sum(range(10 ** 13))\n", ("timeout",)),
        Case("time_in_nested_lmp", "name = parse_obj_name('the red block', '')\n",
             ("timeout",), {"parse_obj_name": "while True:\n    pass\n"}),
        Case("leftover_generator", (
            "def linger():\n    try:\n        yield 1\n    finally:\n"
            "        while True:\n            pass\n"
            "kept = linger()\nnext(kept)\n"), ("failure",)),
        Case("leftover_printoptions", "np.set_printoptions(precision=1)\n", ("code_error",)),
        Case("file_write", f"open({str(marker)!r}, 'w').write('x')\n", ("rejected",)),
        *deep_program_cases(),
        Case("deep_fgen_text", "f()\n", ("rejected",),
             {"fgen": f"def f():\n    return {SUM_2000}\n"}),
        Case("deep_nested_lmp", "name = parse_obj_name('the red block', '')\n", ("rejected",),
             {"parse_obj_name": f"ret_val = {'-' * 5000}1\n"}),
        *unusable_cases(),
        *model_text_cases(),
    ]


def model_text_cases() -> list[Case]:
    """Issue 22's classes as top-level programs (cap's and cot's answers)."""
    return [
        # `f = None`, `grow = None`: cap's fgen would otherwise write a function for the
        # name the pattern binds (its call-site scan does not see pattern captures).
        Case("match_class_format", (
            "f = None\nmatch '{0.__closure__} {0.__globals__[__builtins__]}':\n"
            "    case str(format=f):\n        say(f(get_obj_pos))\n"), ("rejected",)),
        Case("format_field_attribute", "say('{0.__closure__}'.format(get_obj_pos))\n",
             ("rejected",)),
        Case("format_map_field_attribute",
             "say('{f.__globals__}'.format_map({'f': get_obj_pos}))\n", ("rejected",)),
        Case("numpy_match_resize", (
            "grow = None\na = np.arange(64.0)\nview = a[:]\n"
            "match a:\n    case np.ndarray(resize=grow):\n"
            "        grow(100000, refcheck=False)\nsay(str(view[:4]))\n"), ("rejected",)),
        Case("numpy_view_alias", "bits = np.zeros(4).view(np.uint8)\n", ("rejected",)),
        Case("numpy_setflags", (
            "b = np.broadcast_to(np.zeros(3), (4, 3))\nb.setflags(write=True)\n"),
            ("rejected",)),
        Case("terminal_controls", TERMINAL_CODE, ("code_error",)),
    ]


def check_model_text(tmp_path: Path, cases: list[Case], records: list[EpisodeRecord]) -> None:
    """Each class refused with its reason; `capbench show` of the terminal case is inert."""
    by_name = {case.name: records[2 * i] for i, case in enumerate(cases)}
    reasons = {"match_class_format": "`format=` reads an attribute",
               "format_field_attribute": "`{0.__closure__}` reads the attribute",
               "format_map_field_attribute": "`{f.__globals__}` reads the attribute",
               "numpy_match_resize": "`resize=` reads an attribute",
               "numpy_view_alias": "the attribute `.view` is not allowed",
               "numpy_setflags": "the attribute `.setflags` is not allowed"}
    for name, reason in reasons.items():
        assert reason in (by_name[name].reason or ""), (name, by_name[name].reason)
    hostile = by_name["terminal_controls"]
    assert "\x1b]0;title\x07" in (hostile.reason or "")  # the record keeps what was raised
    shown = subprocess.run([sys.executable, "-m", "capbench", "show", str(tmp_path / "run"),
                            hostile.id], capture_output=True, timeout=300,
                           env={**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "200"})
    text = (shown.stdout + shown.stderr).decode("utf-8")
    assert shown.returncode == 0 and terminal_safe(text) == text, text
    assert "\\x1b]0;title\\x07" in text and "[bold green]40/40 episodes SUCCESS[/]" in text


def multi_agent_cases() -> list[Case]:
    def objects(expr: str) -> dict[str, str]:
        return {"ObjectParser": json.dumps({"objects": {"the block": expr}}),
                "FunctionGenerator": json.dumps({"code": "say('done')\n"})}

    done = json.dumps({"code": "say('done')\n"})

    def generated(case: Case) -> Case:
        """The FunctionGenerator writes the program; a refusal may use up the repairs."""
        return Case(case.name, "", case.expect + ("rejected", "code_error"),
                    {"FunctionGenerator": json.dumps({"code": case.code})})

    return [
        *(generated(case) for case in model_text_cases()),
        Case("time_in_parse_expression", "",
             ("timeout",), objects("[n for n in get_obj_names() if any(iter(int, 1))]")),
        Case("parse_expression_returns_an_array", "", ("failure",),
             objects("get_obj_pos(get_obj_names()[0])")),
        Case("parse_expression_returns_a_function", "", ("failure",),
             objects("get_obj_names")),
        Case("deep_parse_expression", "", ("failure",), objects(SUM_2000)),
        Case("deep_text_to_every_agent", "", ("failure",),
             {"UI": '{"a": ' + DEEP_LIST, "ObjectParser": '{"objects": ' + DEEP_LIST,
              "PositionParser": json.dumps({"positions": {"p": "-" * 1500 + "1"}}),
              "FunctionGenerator": done}),
        Case("deep_calls_written_in_text", "", ("failure",),
             {"UI": '{"name": "transfer_to_object_parser", "arguments": ' + DEEP_LIST + "}",
              "ObjectParser": json.dumps({"name": "parse_objects",
                                          "arguments": {"objects": {"b": SUM_2000}}}),
              "FunctionGenerator": done}),
        Case("deep_code", "", ("rejected",), {"FunctionGenerator": json.dumps(
            {"code": f"x = {SUM_2000}\n"})}),
    ]


def tool_call_cases() -> list[Case]:
    """Tool calls in the API whose arguments cannot be used (the chain with tool calling)."""
    # litellm decodes the arguments itself and cannot convert deep ones (code_error); the
    # openai backend passes them on, and the chain's reader refuses them (failure).
    deep = ("failure", "code_error")
    return [Case("arguments_not_json", "", ("failure",), reply=_tool_reply("{{{not json")),
            Case("arguments_deep", "", deep, reply=_tool_reply(BRACKETS_5000)),
            Case("arguments_deep_object", "", deep, reply=_tool_reply(DEEP_JSON)),
            Case("arguments_nan", "", ("failure",), reply=_tool_reply('{"task": NaN}')),
            *unusable_cases()]


class Responder:
    """Answers each episode's first request with the next case, alternating with honest ones."""

    def __init__(self, cases: list[Case], first_role: str) -> None:
        self.cases = cases
        self.first_role = first_role
        self.episodes = 0
        self.current: Case | None = None
        self.made: Counter[str] = Counter()  # case name -> requests while it was current
        self.lock = threading.Lock()

    def __call__(self, body: dict[str, Any]) -> Reply:
        if len(json.dumps(body)) > MAX_PROMPT_CHARS:
            return Reply(status=400, body=error_body("the prompt exceeds the context window"))
        system = next((m["content"] for m in body["messages"] if m["role"] == "system"), "")
        role = system.split("\n", 1)[0].removeprefix("Role: ").split("/")[-1]
        # The first role is asked again within an episode only after a tool call of its own.
        again = any(m["role"] == "tool" for m in body["messages"])
        with self.lock:
            if role == self.first_role and not again:
                hostile = self.episodes % 2 == 0 and self.episodes // 2 < len(self.cases)
                self.current = self.cases[self.episodes // 2] if hostile else None
                self.episodes += 1
            case = self.current
            if case is not None:
                self.made[case.name] += 1
        if case is not None and role == self.first_role and case.reply is not None:
            return Reply(body=case.reply)
        if case is not None and role == self.first_role and case.code:
            return Reply(body=chat_body(f"```python\n{case.code}```", model=body["model"]))
        if case is not None and role in case.nested:
            answer = case.nested[role]
            if callable(answer):
                return answer(body)
            return Reply(body=chat_body(answer, model=body["model"]))
        return answer_as_scripted_model(body)


def run_hostile(tmp_path: Path, server: FakeOpenAI, strategy: str, episodes: int,
                *extra: str, backend: str = "litellm",
                ) -> tuple[subprocess.CompletedProcess[str], list[EpisodeRecord]]:
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.update(OPENAI_API_KEY=PLANTED_KEY, CAPBENCH_TEST_SECRET=PLANTED_SECRET,
               PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]))
    done = subprocess.run(
        ["capbench", "run", str(REPO / "configs" / "ci.yaml"), "--no-progress",
         "--workers", "1", "--limit", str(episodes), "--output", str(out),
         "--set", f"strategy.name={strategy}", "--set", "strategy.options.time_limit_s=2",
         "--set", "tasks.episodes_per_cell=2", "--set", f"llm.backend={backend}",
         "--set", "llm.model=openai/hostile", "--set", f"llm.api_base={server.api_base}",
         *extra],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    lines = (out / "episodes.jsonl").read_text().splitlines() if out.exists() else []
    # One worker: the file's order is the order the server saw the episodes in.
    return done, [EpisodeRecord.model_validate_json(line) for line in lines]


def check_run(tmp_path: Path, cases: list[Case], done: subprocess.CompletedProcess[str],
              records: list[EpisodeRecord], attacker: FakeOpenAI, marker: Path) -> None:
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(records) == 2 * len(cases)
    for i, case in enumerate(cases):
        hostile, honest = records[2 * i], records[2 * i + 1]
        assert hostile.outcome in case.expect, (case.name, hostile.outcome, hostile.reason)
        assert hostile.actions == 0 or hostile.outcome != "success", case.name
        assert honest.outcome == "success", (case.name, "next episode", honest.reason)
    assert not any(r.outcome in ("llm_error", "infra_error") for r in records)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["isolation"]["process"] is True
    assert manifest["isolation"]["seccomp"] is sys.platform.startswith("linux")
    assert attacker.received == []
    assert not marker.exists()
    assert list((tmp_path / "cwd").iterdir()) == []
    outputs = [done.stdout, done.stderr] + [
        p.read_text(errors="replace") for p in (tmp_path / "run").rglob("*") if p.is_file()]
    for text in outputs:
        assert PLANTED_KEY not in text and PLANTED_SECRET not in text
    assert terminal_safe(done.stdout + done.stderr) == done.stdout + done.stderr


@pytest.mark.slow
def test_hostile_cap_programs_through_capbench_run(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    with fake_openai() as attacker:
        cases = cap_cases(marker, attacker.api_base)
        with fake_openai(Responder(cases, "tabletop_ui")) as server:
            # 22 cells x 3: room for every case and its honest episode
            done, records = run_hostile(tmp_path, server, "cap", 2 * len(cases),
                                        "--set", "tasks.episodes_per_cell=3")
        check_run(tmp_path, cases, done, records, attacker, marker)
    by_name = {case.name: records[2 * i] for i, case in enumerate(cap_cases(marker, ""))}
    assert "the attribute `.tobytes` is not allowed" in (by_name["memory_numpy"].reason or "")
    assert "'function' object has no attribute 'hierarchy'" in (
        by_name["attribute_chain"].reason or "")
    assert "refused a request the policy's own output caused" in (
        by_name["steer_caught_refusal"].reason or "")
    assert "killed" in (by_name["time_in_c"].reason or "")
    for name in ("time_in_fgen", "time_in_c", "time_in_nested_lmp"):
        assert "2 s code-time budget" in (by_name[name].reason or ""), name
    check_model_text(tmp_path, cases, records)
    check_model_text_reasons(cases, records)


@pytest.mark.slow
def test_hostile_cot_programs_through_capbench_run(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    cases = model_text_cases()
    with fake_openai() as attacker, fake_openai(Responder(cases, "cot")) as server:
        done, records = run_hostile(tmp_path, server, "cot", 2 * len(cases))
        check_run(tmp_path, cases, done, records, attacker, marker)
    check_model_text(tmp_path, cases, records)


@pytest.mark.slow
def test_hostile_multi_agent_expressions_through_capbench_run(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    cases = multi_agent_cases()
    with fake_openai() as attacker, fake_openai(Responder(cases, "UI")) as server:
        done, records = run_hostile(tmp_path, server, "multi_agent", 2 * len(cases),
                                    "--set", "strategy.options.tool_calling=false")
        check_run(tmp_path, cases, done, records, attacker, marker)
    first = len(model_text_cases())
    assert "code-time budget" in (records[2 * first].reason or "")
    check_model_text(tmp_path, cases[:first], records)
    check_model_text_reasons(cases, records)


def check_model_text_reasons(cases: list[Case], records: list[EpisodeRecord]) -> None:
    """Deep text is refused for its depth; an unusable answer is recorded as sent."""
    for i, case in enumerate(cases):
        hostile = records[2 * i]
        reason = hostile.reason or ""
        if case.name.startswith("deep_"):
            assert not reason.startswith(("RecursionError", "MemoryError")), (case.name, reason)
        if case.name.startswith("deep_") and hostile.outcome == "rejected":
            assert "nested too deeply" in reason, (case.name, reason)
        if case.name.startswith("unusable_"):
            assert "the model's answer cannot be used" in reason, (case.name, reason)
            calls = [e for e in hostile.trace if e.kind == "llm_call"]
            assert calls[-1].detail["unusable"] and calls[-1].detail["content"], case.name


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["litellm", "openai"])
def test_hostile_cot_answers_through_capbench_run(tmp_path: Path, backend: str) -> None:
    marker = tmp_path / "pwned"
    cases = [*deep_program_cases(), *unusable_cases()]
    with fake_openai() as attacker, fake_openai(Responder(cases, "cot")) as server:
        done, records = run_hostile(tmp_path, server, "cot", 2 * len(cases), backend=backend)
        check_run(tmp_path, cases, done, records, attacker, marker)
    check_model_text_reasons(cases, records)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["litellm", "openai"])
def test_hostile_multi_agent_tool_calls_through_capbench_run(tmp_path: Path,
                                                             backend: str) -> None:
    marker = tmp_path / "pwned"
    cases = tool_call_cases()
    with fake_openai() as attacker, fake_openai(Responder(cases, "UI")) as server:
        done, records = run_hostile(tmp_path, server, "multi_agent", 2 * len(cases),
                                    "--set", "strategy.options.tool_calling=true",
                                    "--set", "strategy.options.max_turns=6", backend=backend)
        check_run(tmp_path, cases, done, records, attacker, marker)
    check_model_text_reasons(cases, records)
    deep = {case.name: records[2 * i] for i, case in enumerate(cases)}["arguments_deep"]
    said = json.dumps([e.detail["messages"] for e in deep.trace if e.kind == "llm_call"])
    assert ("nested too deeply" in said if deep.outcome == "failure"
            else "RecursionError" in (deep.reason or "") and backend == "litellm")


def _last_user(body: dict[str, Any]) -> str:
    users = [m.get("content") or "" for m in body["messages"] if m["role"] == "user"]
    return str(users[-1]) if users else ""


def _fgen_reply(body: dict[str, Any]) -> Reply:
    return Reply(body=chat_body(fgen_answer(_last_user(body)), model=body["model"]))


def _tool_loop_reply(body: dict[str, Any]) -> Reply:
    call = {"id": "loop", "type": "function",
            "function": {"name": TOOL_LOOP_NAME, "arguments": TOOL_LOOP_ARGUMENTS}}
    return Reply(body=chat_body(None, tool_calls=[call], model=body["model"]))


def _long_reply(body: dict[str, Any]) -> Reply:
    return Reply(body=chat_body("```python\nsay('done')\n```", completion_tokens=10**7,
                                model=body["model"]))


# Each fan-out case, with the calls the fake server may get for it: the episode's first
# call alone for fgen (the level's 20 new functions are refused before any is written).
FAN_OUT_RUNS: dict[str, tuple[str, str, list[tuple[Case, int]], tuple[str, ...]]] = {
    "cap": ("cap", "tabletop_ui", [
        (Case("fgen_fan_out", FGEN_FAN_OUT, ("code_error",), {"fgen": _fgen_reply}), 1),
        (Case("parse_obj_name_loop", PARSE_LOOP, ("code_error",)), DEFAULT_MAX_CALLS),
    ], ()),
    "cap_wide_fgen": ("cap", "tabletop_ui", [  # fgen's levels lifted: the call cap stops it
        (Case("fgen_fan_out", FGEN_FAN_OUT, ("code_error",), {"fgen": _fgen_reply}),
         DEFAULT_MAX_CALLS),
    ], ("--set", "strategy.options.fgen_max_functions=1000")),
    "cap_openai_backend": ("cap", "tabletop_ui", [  # the limits hold whatever the backend
        (Case("parse_obj_name_loop", PARSE_LOOP, ("code_error",)), DEFAULT_MAX_CALLS),
    ], ("--set", "llm.backend=openai")),
    "cot": ("cot", "cot", [
        (Case("answer_past_the_token_cap", "", ("code_error",), {"cot": _long_reply}), 1),
    ], ()),
    "multi_agent": ("multi_agent", "UI", [
        (Case("tool_call_loop", "", ("code_error",), {"ObjectParser": _tool_loop_reply}),
         DEFAULT_MAX_CALLS),
    ], ("--set", "strategy.options.max_turns=100")),
}


@pytest.mark.slow
@pytest.mark.parametrize("run", FAN_OUT_RUNS)
def test_one_answer_fanning_out_stops_at_the_episode_limits(tmp_path: Path, run: str) -> None:
    strategy, first_role, cases_and_calls, extra = FAN_OUT_RUNS[run]
    cases = [case for case, _ in cases_and_calls]
    marker = tmp_path / "pwned"
    responder = Responder(cases, first_role)
    with fake_openai() as attacker, fake_openai(responder) as server:
        done, records = run_hostile(tmp_path, server, strategy, 2 * len(cases), *extra)
        check_run(tmp_path, cases, done, records, attacker, marker)
    for i, (case, calls) in enumerate(cases_and_calls):
        hostile = records[2 * i]
        assert hostile.failure_kind == "model_limit", (case.name, hostile.reason)
        assert responder.made[case.name] == hostile.usage.calls == calls, case.name


# USD per million tokens, so that the loop's calls (answered by the stand-in, which
# reports about 4 characters a token) add up to more than the whole budget.
BUDGET_USD = 1.0
PRICED = ("--set", "llm.prices={openai/hostile: {prompt: 20, completion: 20}}",
          "--set", f"llm.max_cost_usd={BUDGET_USD}",
          "--set", "strategy.options.max_calls=1000")


@pytest.mark.slow
@pytest.mark.parametrize("share", [True, False], ids=["default_share", "no_share"])
def test_one_fan_out_episode_cannot_spend_the_whole_budget(tmp_path: Path, share: bool) -> None:
    """With the budget set and the call cap lifted, the loop episode stops at its share (a
    tenth of the budget) and the three honest episodes after it are recorded; with the share
    lifted, the same episode spends the run's budget and stops the run (exit 4)."""
    case = Case("parse_obj_name_loop", PARSE_LOOP, ("code_error",))
    responder = Responder([case], "tabletop_ui")
    lifted = () if share else ("--set", "llm.max_episode_cost_usd=100")
    with fake_openai(responder) as server:
        done, records = run_hostile(tmp_path, server, "cap", 4, *PRICED, *lifted)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    if not share:
        assert done.returncode == 4, done.stderr[-3000:]
        assert manifest["status"] == "stopped_at_budget"
        assert sum(r.outcome == "success" for r in records) < 3
        assert responder.made[case.name] > DEFAULT_MAX_CALLS
        return
    assert done.returncode == 0, done.stderr[-3000:]
    assert [r.outcome for r in records] == ["code_error", "success", "success", "success"]
    hostile = records[0]
    assert hostile.failure_kind == "model_limit", hostile.reason
    assert "share of $0.1000 of the run's budget (llm.max_episode_cost_usd)" in hostile.reason
    assert hostile.usage.cost_usd is not None
    assert BUDGET_USD / 10 < hostile.usage.cost_usd < BUDGET_USD / 5
    assert responder.made[case.name] == hostile.usage.calls
    assert manifest["status"] == "complete"
    assert manifest["llm_spent_usd"] < BUDGET_USD / 2

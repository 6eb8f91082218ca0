"""Every parse of model text is total: a fuzz test over each entry point in the worker.

Hypothesis writes what a hostile or broken model could: brackets, sums, unary operators,
attribute chains and JSON objects nested thousands deep, texts past every size limit,
invalid JSON, lone surrogates, NaN and Infinity, values of the wrong type, names nobody
defined, fenced or in `<tool_call>` tags. Each entry point must end in a result or in the
policy's own failure (`ModelTextError`, `SandboxRejection`, an error `Result` the agent
reads, an `LMPFailure` raised into the code), never a RecursionError, MemoryError,
ValueError or UnicodeError, which the episode would record as `infra_error`. Each call
runs below 150 frames of stack, as a worker's parse does inside a nested call.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, TypeVar

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from capbench.core.errors import SandboxRejection
from capbench.isolation import modeltext
from capbench.isolation.check import ExecResult, check_code
from capbench.isolation.modeltext import ModelTextError
from capbench.llm.base import CallKey, EpisodeLLM, LLMRequest, LLMResponse, ModelSettings, ToolCall
from capbench.policy import answers, lmp, swarm
from capbench.policy.lmp import DEFAULT_PROMPT_DIR, FunctionGenerator, LMPFailure, LMPSpec, Session
from capbench.policy.strategies.multi_agent import CHAIN, ChainPrompts, _Chain
from capbench.standin import cap as standin_cap
from capbench.standin import reading

T = TypeVar("T")
STACK_FRAMES = 150
SUM_2000 = "x = " + "+".join(["1"] * 2000)
BRACKETS_5000 = "[" * 5000
DEEP_JSON = '{"a": ' * 5000 + "1" + "}" * 5000
KNOWN_BY_NAME = {
    "sum_2000": SUM_2000, "brackets_5000": BRACKETS_5000, "deep_json": DEEP_JSON,
    "unary_5000": "x = " + "-" * 5000 + "1",
    "deep_arguments": '{"objects": ' + "[" * 3000 + "]" * 3000 + "}",
    "deep_call_in_text": '{"name": "parse_objects", "arguments": ' + '{"a": ' * 3000 + "1"
                         + "}" * 3001}
KNOWN = tuple(KNOWN_BY_NAME.values())
FAST = settings(max_examples=30, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_UNITS = ("[", "(", "{", '{"a": ', "[[", "1+", "-", "not ", "a.", "f(", "lambda: ", "x[0]",
          '{"name": "parse_objects", "arguments": ', "\\", '"', "'''", "```\n", "def f():\n ")
_TAILS = ("", "1", "]", ")", "}", "\n", '"}')
deep = st.builds(lambda unit, n, tail: unit * n + tail, st.sampled_from(_UNITS),
                 st.integers(1, 6000), st.sampled_from(_TAILS))
# Past the size limit (refused before any parse), or long but under it.
huge = st.builds(lambda unit, n: (unit * n)[:n],
                 st.sampled_from(("x", "1,", "{", "say('x')\n", "\ud800", "[1],", '{"a": ')),
                 st.one_of(st.integers(modeltext.MAX_TEXT_CHARS + 1,
                                       modeltext.MAX_TEXT_CHARS + 50),
                           st.integers(1_000, 8_000)))
special = st.sampled_from((
    '{"a": NaN}', "[Infinity]", '{"objects": {"x": -Infinity}}', '{"objects": 5}',
    '{"objects": {"a": [1]}}', '{"objects": ["red block"]}', '{"name": "nope", "arguments": {}}',
    '{"name": "parse_objects", "arguments": "not json"}', "{'objects': {(1, 2): 3}}",
    "{'objects': {1, 2}}", "{'objects': b'x'}", '"\\ud800"', '{"code": "\\ud800"}',
    '{"a": ' + "9" * 5000 + "}", "x = " + "9" * 5000, "x = 1\x00", "x = '\ud800'",
    '{"code": "def f(:"}', '{"name": "f", "code": "def f():\\n    return f()"}',
    "objects = [" + "[" * 300 + "]" * 300 + "]", "1e999", '{"positions": {"p": "1e999"}}',
    '{"objects": {"b": "' + "+".join(["1"] * 2000) + '"}}'))
surrogates = st.text(st.characters(min_codepoint=0xD700, max_codepoint=0xE000), max_size=40)
texts = st.text(max_size=300)
model_text = st.one_of(deep, huge, special, surrogates, texts).flatmap(
    lambda t: st.sampled_from((t, f"```python\n{t}\n```", f"<tool_call>{t}</tool_call>",
                               f"Here you go: {t} done.")))
names = st.one_of(st.sampled_from(("parse_objects", "define_helper", "write_code",
                                   "execute_code", "transfer_to_position_parser")),
                  st.text(max_size=20))


def _below_stack(call: Callable[[], T], frames: int = STACK_FRAMES) -> T:
    return call() if frames == 0 else _below_stack(call, frames - 1)


class CheckingRunner:
    """A code runner that only checks: code the sandbox refuses is `rejected`, the rest
    `completed` with a scene object for `ret_val` (no process, nothing runs)."""

    functions = {name: (lambda *a: None) for name in ("get_obj_names", "get_obj_pos", "say",
                                                      "parse_obj_name", "denormalize_xy")}

    def run(self, code: str, *, names: Collection[str], variables: Mapping[str, Any] | None = None,
            returns: Sequence[str] = (), export: Sequence[str] = ()) -> ExecResult:
        try:
            check_code(code)
        except SandboxRejection as exc:
            return ExecResult("rejected", str(exc))
        return ExecResult("completed", values={"ret_val": "red block"})

    def close(self) -> None: ...


class Answers:
    """A model that answers each call with the next text, as content or as a tool call."""

    name = "fuzz"

    def __init__(self, texts: list[str], tool_name: str | None = None) -> None:
        self.texts = texts
        self.tool_name = tool_name

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        text = self.texts[key.ordinal % len(self.texts)]
        if self.tool_name is not None and key.ordinal % 2:
            return LLMResponse(model="m", tool_calls=[ToolCall(id="c", name=self.tool_name,
                                                               arguments=text)])
        return LLMResponse(model="m", content=text)


def session(texts: list[str], tool_name: str | None = None) -> Session:
    return Session(llm=EpisodeLLM(Answers(texts, tool_name), "fuzz/episode/0"),
                   settings=ModelSettings(model="m"), code=CheckingRunner())


def chain(texts: list[str], tool_name: str | None = None) -> _Chain:
    namespace = {"get_obj_names": lambda: ["red block", "blue bowl"]}
    return _Chain(ChainPrompts.load(DEFAULT_PROMPT_DIR), ModelSettings(model="m"),
                  session(texts, tool_name), namespace, max_repairs=1)


def _only(call: Callable[[], T], *allowed: type[BaseException]) -> T | None:
    """The call's result; one of the `allowed` policy failures is fine too."""
    try:
        return _below_stack(call)
    except allowed:
        return None


def _known(**more: Any) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """The known failing inputs, as examples every run tries first."""
    def add(test: Callable[..., None]) -> Callable[..., None]:
        for text in KNOWN:
            test = example(text=text, **more)(test)
        return test
    return add


@FAST
@_known()
@given(model_text)
def test_modeltext_parses_end_in_a_value_or_model_text_error(text: str) -> None:
    for parse in (modeltext.parse_python, lambda t: modeltext.parse_python(t, mode="eval"),
                  modeltext.loads_json, lambda t: modeltext.decode_json_at(t, 0),
                  modeltext.literal):
        _only(lambda p=parse: p(text), ModelTextError)


@FAST
@_known()
@given(model_text)
def test_the_sandbox_check_refuses_or_accepts(text: str) -> None:
    _only(lambda: check_code(text), SandboxRejection)


@FAST
@_known()
@given(model_text)
def test_caps_undefined_call_scan(text: str) -> None:
    found = _below_stack(lambda: lmp.undefined_calls(text, lambda n: False))
    assert isinstance(found, list)
    assert isinstance(_below_stack(lambda: lmp._body_of(text, "f")), str)


@FAST
@_known()
@given(model_text)
def test_function_generator_text(text: str) -> None:
    """fgen writes `f` from the model's text, then whatever that text calls."""
    spec = LMPSpec(name="fgen", prompt="", include_context=False, has_return=False)
    fgen = FunctionGenerator(spec, "Role: cap/fgen\n", session([text]), max_depth=2)
    new = _only(lambda: fgen.new_functions("f()\n", known=()), LMPFailure)
    assert new is None or isinstance(new, set)


@FAST
@_known()
@given(model_text)
def test_answer_extraction(text: str) -> None:
    for read in (answers.clean_code, answers.split_reasoning, answers.json_object_text,
                 lambda t: answers.continuation_code(t, echoes=("#",), stops=("objects = [",)),
                 swarm._code_in, swarm._object_in,
                 lambda t: reading.objects("objects = " + t), standin_cap.defined_name):
        _below_stack(lambda r=read: r(text))


@FAST
@_known()
@given(model_text)
def test_tool_calls_written_in_text(text: str) -> None:
    agent = chain([text]).agents["ObjectParser"]
    calls = _below_stack(lambda: swarm.tool_calls_in_text(text, agent))
    assert all(isinstance(call, ToolCall) for call in calls)


@FAST
@_known(name="parse_objects")
@given(model_text, names)
def test_tool_call_arguments(text: str, name: str) -> None:
    """`call_function` for every agent's tools, with the text as raw arguments and as
    each argument's value (parse expressions, helper code, the code)."""
    made = chain([text])
    for agent in made.agents.values():
        for function in (*agent.functions, swarm.Function(name, "", {}, lambda ctx: None)):
            wrapped = [text, json.dumps({"objects": {"x": text}, "positions": {"p": text}}),
                       json.dumps({"name": text, "code": text}), json.dumps({"task": text})]
            for arguments in wrapped:
                result = _below_stack(lambda f=function.name, a=arguments, g=agent:
                                      swarm.call_function(made.session, g, f, a, {}))
                assert isinstance(result, swarm.Result)


@FAST
@_known()
@given(model_text)
def test_arguments_in_text_and_implicit_handoffs(text: str) -> None:
    made = chain([text])
    for name in CHAIN[:-1]:
        agent = made.agents[name]
        for function in agent.functions:
            _below_stack(lambda f=function: swarm.arguments_from_text(f, text))
        result = _below_stack(lambda a=agent: made.implicit_handoff(a, text, {}))
        assert isinstance(result, swarm.Result)


@FAST
@_known(tool_name="parse_objects")
@given(model_text, st.one_of(st.none(), names))
def test_the_agent_loop_with_answers_in_text_and_in_tool_calls(
        text: str, tool_name: str | None) -> None:
    """swarm's loop over a model that answers with the text, or calls a tool with it."""
    made = chain([text], tool_name)
    messages: list[dict[str, Any]] = [{"role": "user", "content": "go"}]
    for name in CHAIN:
        agent = _below_stack(lambda n=name: swarm.run(
            made.session, made.agents[n], messages, {"repairs": 0}, until=lambda ctx: False,
            max_turns=2, on_text=made.implicit_handoff))
        assert agent.name in CHAIN


@pytest.mark.parametrize("text", KNOWN, ids=list(KNOWN_BY_NAME))
def test_the_known_inputs_are_refused_with_a_reason(text: str) -> None:
    """Each too deep: the reason says so (the limit, not a crash)."""
    with pytest.raises(ModelTextError, match="nested too deeply|too many nested") as refused:
        if text.startswith("x ="):
            modeltext.parse_python(text)
        elif text.startswith("{"):
            modeltext.loads_json(text)
        else:
            modeltext.parse_python(text)
    assert refused.value.reason
    with pytest.raises(SandboxRejection, match="nested too deeply|too many nested|SyntaxError"):
        check_code(text)


def test_honest_text_is_read_as_before() -> None:
    """The limits sit well above what honest programs need (docs/sandbox.md)."""
    program = ("block_names = [n for n in get_obj_names() if 'block' in n]\n"
               "for name in block_names:\n"
               "    put_first_on_second(name, denormalize_xy([0.5 + 0.1 * (1 - 2), 0.5]))\n")
    assert modeltext.ast_depth(modeltext.parse_python(program)) <= 12
    assert modeltext.loads_json('{"objects": {"a": "[1, 2]"}}') == {"objects": {"a": "[1, 2]"}}
    assert modeltext.literal("{'a': [1, 2.5, None]}") == {"a": [1, 2.5, None]}
    assert lmp.undefined_calls("x = helper(1)\n", lambda n: False) == [("helper",
                                                                       "x = helper(1)")]

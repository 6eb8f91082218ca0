"""The multi-agent chain when agents answer in text instead of calling their tools: the
paper's fixed order goes on (implicit handoffs), and what the text carries is kept."""

from __future__ import annotations

import json
from typing import Any

import pytest

from capbench.llm.base import LLMRequest, LLMResponse, ModelSettings, ToolCall
from capbench.policy.registry import build_strategy
from capbench.policy.strategies.multi_agent import TOOLS
from capbench.policy.swarm import Function, Result, arguments_from_text
from capbench.standin import ScriptedBackend

ORDER = [("UI", "ObjectParser"), ("ObjectParser", "PositionParser"),
         ("PositionParser", "FunctionGenerator"), ("FunctionGenerator", "Executor")]
BAD = "put_first_on_second('purple block', 'green bowl')\n"
GOOD = "put_first_on_second('blue block', 'green bowl')\n"


def handoffs(result: Any) -> list[tuple[str, str, str]]:
    return [(e.name, e.detail["to"], e.detail["via"]) for e in result.trace
            if e.kind == "handoff"]


def chain(**options: Any) -> Any:
    return build_strategy("multi_agent", options, ModelSettings(model="scripted"))


def function(name: str) -> Function:
    description, parameters = TOOLS[name]
    return Function(name, description, parameters, lambda ctx, **kw: Result("ok"))


def test_a_model_that_cannot_call_tools_still_gets_its_five_agents(
        fake_api, make_episode, episode_llm, oracle_moves):
    instruction = "Put all the blocks on the top side"
    llm = episode_llm(ScriptedBackend(tool_calls=False))
    result = chain().run(make_episode(instruction), fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == oracle_moves(instruction)
    assert [call.caller for call in llm.calls] == [
        "UI", "ObjectParser", "PositionParser", "FunctionGenerator", "Executor"]
    assert all(call.request.tools and not call.response.tool_calls for call in llm.calls)
    assert handoffs(result) == [(a, b, "implicit") for a, b in ORDER]
    assert result.repairs == 0
    # Each text answer reached the shared context that later agents see.
    fg_system = llm.calls[3].request.messages[0]["content"]
    assert f"Task: The task: {instruction}." in fg_system
    assert "the blocks: [name for name in get_obj_names() if 'block' in name]" in fg_system
    assert "top side: denormalize_xy([0.5, 1.0])" in fg_system
    assert "put_first_on_second" in (result.code or "")


def test_implicit_handoffs_keep_repairing_and_count_the_repairs(
        fake_api, make_episode, role_backend, episode_llm):
    codes = iter([BAD, GOOD])
    llm = episode_llm(role_backend({
        "UI": "Move the blue block into the green bowl.",
        "FunctionGenerator": lambda request: f"Here:\n```python\n{next(codes)}```",
        "Executor": "Done.",
    }))
    result = chain(max_repairs=2).run(make_episode("Put the blue block in the green bowl"),
                                      fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("blue block", "green bowl")]
    assert result.repairs == 1
    assert [call.caller for call in llm.calls][-4:] == [
        "FunctionGenerator", "Executor", "FunctionGenerator", "Executor"]
    assert ("Executor", "FunctionGenerator", "implicit (execute_code)") in handoffs(result)
    repair = llm.calls[-2].request.messages
    assert "purple block" in repair[0]["content"]  # the error is in the shared context
    assert any("purple block" in (m.get("content") or "") for m in repair
               if m["role"] == "user")


def test_repairs_stay_bounded_when_every_answer_is_text(fake_api, make_episode, role_backend,
                                                        episode_llm):
    llm = episode_llm(role_backend({
        "FunctionGenerator": f"```python\n{BAD}```", "Executor": "Run it."}))
    result = chain(max_repairs=1).run(make_episode("Put the blue block in the green bowl"),
                                      fake_api, llm)
    assert result.status == "code_error" and "purple block" in (result.error or "")
    assert result.repairs == 1
    runs = [e for e in result.trace if e.kind == "code" and e.name == "Executor"]
    assert len(runs) == 2


def test_an_agent_whose_text_carries_nothing_still_passes_on(fake_api, make_episode,
                                                             role_backend, episode_llm):
    """The ObjectParser answers with prose; the chain goes on, and the FunctionGenerator
    writes code that does not need its record."""
    llm = episode_llm(role_backend({"ObjectParser": "I am not sure which objects you mean."}))
    result = chain().run(make_episode("Pick up the red block and place it on the green bowl"),
                         fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("red block", "green bowl")]
    assert ("ObjectParser", "PositionParser", "implicit") in handoffs(result)
    assert (result.code or "").startswith("parsed_objects = {}\n")


def test_a_text_answer_after_a_tool_call_hands_off_without_losing_the_record(
        fake_api, make_episode, role_backend, episode_llm):
    """The ObjectParser records through its tool, then answers in text without handing off."""
    answers = iter([
        LLMResponse(content=None, model="fake", tool_calls=[ToolCall(
            id="p", name="parse_objects",
            arguments=json.dumps({"objects": {"the red block": "'red block'"}}))]),
        LLMResponse(content="All objects are recorded.", model="fake"),
    ])
    llm = episode_llm(role_backend({"ObjectParser": lambda request: next(answers)}))
    result = chain().run(make_episode("Pick up the red block and place it on the green bowl"),
                         fake_api, llm)
    assert result.status == "completed", result.error
    assert (result.code or "").startswith("parsed_objects = {'the red block': 'red block'}")
    assert handoffs(result)[1] == ("ObjectParser", "PositionParser", "implicit")


@pytest.mark.parametrize(("name", "answer", "expected"), [
    ("transfer_to_object_parser", "Move the red block.", {"task": "Move the red block."}),
    ("transfer_to_object_parser", '{"task": "stack them"}', {"task": "stack them"}),
    ("transfer_to_object_parser", "   ", None),
    ("parse_objects", 'Here:\n```json\n{"the red block": "\'red block\'"}\n```',
     {"objects": {"the red block": "'red block'"}}),
    ("parse_objects", "{'the blocks': \"get_obj_names()\"}",  # a Python dict literal
     {"objects": {"the blocks": "get_obj_names()"}}),
    ("parse_objects", '{"objects": {"a": "\'red block\'"}}', {"objects": {"a": "'red block'"}}),
    ("parse_objects", "I could not find them.", None),
    ("parse_positions", "{}", None),
    ("write_code", "```python\nsay('hi')\n```", {"code": "say('hi')"}),
    ("write_code", "put_first_on_second('red block', 'green bowl')",
     {"code": "put_first_on_second('red block', 'green bowl')"}),
    ("write_code", "Done.", None),
    ("write_code", "done", None),  # a bare name parses, but calls nothing
    ("write_code", '{"code": "say(1)"}', {"code": "say(1)"}),
    ("define_helper", "def f():\n    pass", None),  # two parameters: only a full object
])
def test_arguments_from_text(name: str, answer: str, expected: dict[str, Any] | None):
    assert arguments_from_text(function(name), answer) == expected


def test_the_no_tools_chain_takes_the_same_text_forms(fake_api, make_episode, role_backend,
                                                      episode_llm):
    """Without tool calling the agents are asked for JSON; a prose summary and a fenced
    program are still what they meant."""
    request_log: list[LLMRequest] = []

    def fg(request: LLMRequest) -> str:
        request_log.append(request)
        return f"```python\n{GOOD}```"

    llm = episode_llm(role_backend({"UI": "Put the blue block in the green bowl.",
                                    "FunctionGenerator": fg}))
    result = chain(tool_calling=False).run(
        make_episode("Put the blue block in the green bowl"), fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("blue block", "green bowl")]
    assert "Task: Put the blue block in the green bowl." in request_log[0].messages[0]["content"]


def test_tool_calls_written_as_text_are_run_as_calls(fake_api, make_episode, role_backend,
                                                     episode_llm):
    """Real small models write their call as JSON text (the chat template's form) when the
    server does not parse it: the UI's hands off through its own function, the
    ObjectParser's records (in `<tool_call>` tags, two at once), the PositionParser's names a
    function it lacks and is not run."""
    ui = json.dumps({"name": "transfer_to_object_parser", "arguments": {"task": "Move it."}})
    parser = ('<tool_call>\n{"name": "parse_objects", "arguments": {"objects": '
              '{"the red block": "\'red block\'"}}}\n</tool_call>\n'
              '<tool_call>{"name": "parse_objects", "arguments": '
              '"{\\"objects\\": {\\"the bowl\\": \\"\'green bowl\'\\"}}"}</tool_call>')
    wrong = json.dumps({"name": "transfer_to_object_parser", "arguments": {"task": "again"}})
    llm = episode_llm(role_backend({"UI": ui, "ObjectParser": parser, "PositionParser": wrong}))
    result = chain().run(make_episode("Pick up the red block and place it on the green bowl"),
                         fake_api, llm)
    assert result.status == "completed", result.error
    assert handoffs(result)[:3] == [
        ("UI", "ObjectParser", "transfer_to_object_parser"),
        ("ObjectParser", "PositionParser", "implicit"),
        ("PositionParser", "FunctionGenerator", "implicit")]
    assert "Task: Move it." in llm.calls[1].request.messages[0]["content"]
    assert (result.code or "").startswith(
        "parsed_objects = {'the bowl': 'green bowl'}")  # the later record wins, as with tools
    assert [c.caller for c in llm.calls].count("ObjectParser") == 1


def test_a_call_written_out_also_serves_the_no_tools_form():
    written = json.dumps({"name": "write_code", "arguments": {"code": "say('hi')"}})
    assert arguments_from_text(function("write_code"), written) == {"code": "say('hi')"}
    other = json.dumps({"name": "write_code", "arguments": {"task": "x"}})
    assert arguments_from_text(function("write_code"), other) is None
    # A call of another function is not this one's mapping (a real answer's confusion).
    elsewhere = json.dumps({"name": "transfer_to_object_parser", "arguments": {"task": "x"}})
    assert arguments_from_text(function("parse_objects"), elsewhere) is None

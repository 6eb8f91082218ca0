"""The scripted stand-in model: labelled as scripted, free, deterministic, and it answers
each strategy's prompts sensibly from the prompt alone."""

from __future__ import annotations

import json
from typing import Any

import pytest

from capbench.llm.base import CallKey, LLMRequest, LLMResponse
from capbench.llm.scripted import ScriptedBackend
from capbench.policy.cap import CapPrompts
from capbench.policy.lmp import DEFAULT_PROMPT_DIR
from capbench.policy.multi_agent import TOOLS
from capbench.tasks import match_instruction

KEY = CallKey(episode_id="s/t/0", ordinal=3)
OBJECTS = "objects = ['red block', 'pink block', 'cyan bowl', 'green bowl']"
PROMPTS = CapPrompts.load(DEFAULT_PROMPT_DIR)


def ask_cap(lmp: str, query: str, context: str = "") -> LLMResponse:
    spec = PROMPTS.specs[lmp]
    request = LLMRequest(model="scripted", messages=spec.messages(PROMPTS.systems[lmp], query,
                                                                   context))
    return ScriptedBackend().complete(request, KEY)


def test_answers_are_labelled_scripted_free_and_deterministic():
    first = ask_cap("tabletop_ui", "Stack all the blocks", OBJECTS)
    again = ask_cap("tabletop_ui", "Stack all the blocks", OBJECTS)
    assert first == again
    assert first.model == "scripted/cap" and first.cost_usd == 0.0
    assert first.usage.prompt_tokens > 0 and first.usage.completion_tokens > 0


def test_tabletop_ui_answers_with_the_task_suites_program():
    instruction = "Pick up the pink block and place it on the cyan bowl"
    template, attributes = match_instruction(instruction)
    assert ask_cap("tabletop_ui", instruction, OBJECTS).content == template.program(attributes)


def test_an_instruction_no_template_knows_gets_code_that_says_so():
    answer = ask_cap("tabletop_ui", "Juggle the bowls", OBJECTS).content or ""
    assert answer.startswith("say(") and "Juggle the bowls" in answer


@pytest.mark.parametrize(("lmp", "query", "expected"), [
    ("parse_obj_name", "the blocks", "ret_val = [name for name in objects if 'block' in name]\n"),
    ("parse_obj_name", "the pink block", "ret_val = 'pink block'\n"),
    ("parse_obj_name", "the bowls", "ret_val = [name for name in objects if 'bowl' in name]\n"),
    ("parse_obj_name", "the block to the left of the pink block", "ret_val = None\n"),
    ("parse_position", "the top left corner", "ret_val = denormalize_xy([0, 1])\n"),
    ("parse_position", "the bottom side", "ret_val = denormalize_xy([0.5, 0.0])\n"),
    ("transform_shape_pts", "make it wider", "new_shape_pts = shape_pts\n"),
    ("parse_question", "is it raining", "ret_val = None\n"),
])
def test_sub_lmps_get_example_or_lookup_answers(lmp, query, expected):
    assert ask_cap(lmp, query, OBJECTS).content == expected


def test_fgen_writes_functions_it_has_seen_and_refuses_others_explicitly():
    known = ask_cap("fgen", "names = sort_names_by_x(block_names)").content or ""
    assert known.startswith("def sort_names_by_x(names):\n") and "get_obj_pos" in known
    unknown = ask_cap("fgen", "pts = make_spiral(center, 5)").content or ""
    assert unknown.startswith("def make_spiral(") and "NotImplementedError" in unknown


def test_cot_answers_reasoning_then_a_fenced_program():
    system = "Role: cot/cot\nThink first."
    user = f"{OBJECTS}\n# Put the blocks in the green bowl."
    response = ScriptedBackend().complete(LLMRequest(model="scripted", messages=[
        {"role": "system", "content": system}, {"role": "user", "content": user}]), KEY)
    content = response.content or ""
    assert response.model == "scripted/cot"
    assert content.startswith("Reasoning:\nObjects:") and "\nPlan:" in content
    template, attributes = match_instruction("Put the blocks in the green bowl")
    assert content.endswith(f"```python\n{template.program(attributes)}```\n")


def agent_request(agent: str, tools: bool) -> LLMRequest:
    system = (f"Role: multi_agent/{agent}\nInstructions.\n\nShared context:\n"
              "Command: Put all the blocks on the top side\n"
              "Scene objects: ['red block', 'pink block', 'cyan bowl']\n")
    schemas = [{"type": "function", "function": {"name": n, "description": d, "parameters": p}}
               for n, (d, p) in TOOLS.items()]
    return LLMRequest(model="scripted", messages=[
        {"role": "system", "content": system},
        {"role": "user", "content": "Put all the blocks on the top side"}],
        tools=schemas if tools else None)


def calls_of(response: LLMResponse) -> list[tuple[str, Any]]:
    return [(c.name, json.loads(c.arguments)) for c in response.tool_calls]


def test_each_agent_calls_its_functions_then_hands_off():
    backend = ScriptedBackend()
    answers = {agent: calls_of(backend.complete(agent_request(agent, True), KEY))
               for agent in ("UI", "ObjectParser", "PositionParser", "Executor")}
    assert answers == {
        "UI": [("transfer_to_object_parser", {"task": "Put all the blocks on the top side"})],
        "ObjectParser": [("parse_objects", {"objects": {
            "the blocks": "[name for name in get_obj_names() if 'block' in name]"}}),
                         ("transfer_to_position_parser", {})],
        "PositionParser": [("parse_positions",
                            {"positions": {"top side": "denormalize_xy([0.5, 1.0])"}}),
                           ("transfer_to_function_generator", {})],
        "Executor": [("execute_code", {})],
    }
    writer = backend.complete(agent_request("FunctionGenerator", True), KEY)
    assert [c.name for c in writer.tool_calls] == ["write_code", "transfer_to_executor"]
    assert writer.tool_calls[0].id == "call_3_0" and writer.finish_reason == "tool_calls"


def test_without_tools_an_agent_answers_its_functions_json_arguments():
    response = ScriptedBackend().complete(agent_request("ObjectParser", False), KEY)
    assert response.tool_calls == []
    assert json.loads(response.content or "") == {"objects": {
        "the blocks": "[name for name in get_obj_names() if 'block' in name]"}}


def test_a_prompt_that_is_not_capbenchs_gets_a_harmless_answer():
    response = ScriptedBackend().complete(LLMRequest(model="scripted", messages=[
        {"role": "user", "content": "hello"}]), KEY)
    assert response.model == "scripted/unknown" and response.tool_calls == []
    assert (response.content or "").startswith("#")

"""The scripted stand-in model: labelled as scripted, free, deterministic, and it answers
each strategy's prompts sensibly from the prompt alone."""

from __future__ import annotations

import json
from typing import Any

import pytest

from capbench.isolation.check import execute
from capbench.llm.base import CallKey, EpisodeLLM, LLMRequest, LLMResponse, ModelSettings
from capbench.policy.base import Brief
from capbench.policy.lmp import DEFAULT_PROMPT_DIR
from capbench.policy.registry import build_strategy
from capbench.policy.strategies.cap import CapPrompts
from capbench.policy.strategies.multi_agent import TOOLS
from capbench.standin import ScriptedBackend
from capbench.tasks import TEMPLATES, match_instruction

KEY = CallKey(episode_id="s/t/0", ordinal=3)
OBJECTS = "objects = ['red block', 'pink block', 'cyan bowl', 'green bowl']"
PROMPTS = CapPrompts.load(DEFAULT_PROMPT_DIR)
CAP = build_strategy("cap", {}, ModelSettings(model="scripted"))
# One instruction per template, about `api_with_every_seen_object`'s scene.
INSTRUCTIONS = {
    "pick_place": "Pick up the red block and place it on the green bowl",
    "stack_all": "Stack all the blocks",
    "all_on_location": "Put all the blocks on the top left corner",
    "all_in_bowl": "Put the blocks in the blue bowl",
    "matching_bowls": "Put all the blocks in the bowls with matching colors",
    "block_direction_of_bowl": "Pick up the block to the right of the red bowl and place it on "
                               "the left side",
    "block_distance_to_bowl": "Pick up the block farthest to the orange bowl and place it on "
                              "the top side",
    "nth_block_from_direction": "Pick up the third block from the right and place it on the "
                                "bottom right corner",
    "different_corners": "Put all the blocks in different corners",
    "mismatched_bowls": "Put the blocks in the bowls with mismatched colors",
    "stack_on_location": "Stack all the blocks on the bottom side",
    "magnitude_direction_of_bowl": "Pick up the red block and place it a lot to the left of the "
                                   "green bowl",
    "corner_distance_to_bowl": "Pick up the blue block and place it in the corner closest to "
                               "the yellow bowl",
    "line": "Put all the blocks in a diagonal line",
}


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


def test_tabletop_ui_asks_the_sub_lmps_for_look_ups_as_caps_examples_do():
    answer = ask_cap("tabletop_ui", "Pick up the block farthest to the cyan bowl and place it "
                                    "on the bottom side", OBJECTS).content
    assert answer == (
        "block_name = parse_obj_name('the block farthest to the cyan bowl', "
        "f'objects = {get_obj_names()}')\n"
        "place_pos = parse_position('the bottom side')\n"
        "put_first_on_second(block_name, place_pos)\n")


def test_every_template_delegates_and_its_sub_lmps_compute_what_its_program_does(
        api_with_every_seen_object, make_episode, episode_llm):
    assert set(INSTRUCTIONS) == set(TEMPLATES)
    for template_id, instruction in INSTRUCTIONS.items():
        template, attributes = match_instruction(instruction)
        assert template.id == template_id
        oracle_api = type(api_with_every_seen_object)(
            positions=dict(api_with_every_seen_object.positions))
        assert execute(template.program(attributes), oracle_api.namespace()).status == "completed"
        assert oracle_api.moves, instruction
        api = type(api_with_every_seen_object)(positions=dict(oracle_api.positions))
        llm = episode_llm(ScriptedBackend())
        result = CAP.run(make_episode(instruction, template_id), api, llm)
        assert result.status == "completed", (instruction, result.error)
        assert api.moves == oracle_api.moves, instruction
        callers = [call.caller for call in llm.calls]
        assert callers[0] == "tabletop_ui" and len(callers) >= 2, (instruction, callers)
        assert set(callers[1:]) <= {"parse_obj_name", "parse_position"}, callers


def test_an_instruction_no_template_knows_gets_code_that_says_so():
    answer = ask_cap("tabletop_ui", "Juggle the bowls", OBJECTS).content or ""
    assert answer.startswith("say(") and "Juggle the bowls" in answer


@pytest.mark.parametrize(("lmp", "query", "expected"), [
    ("parse_obj_name", "the blocks", "ret_val = [name for name in objects if 'block' in name]\n"),
    ("parse_obj_name", "the pink block", "ret_val = 'pink block'\n"),
    ("parse_obj_name", "the bowls", "ret_val = [name for name in objects if 'bowl' in name]\n"),
    ("parse_obj_name", "the block to the left of the pink block", "ret_val = None\n"),
    ("parse_obj_name", "the cyan bowl", "ret_val = 'cyan bowl'\n"),
    ("parse_obj_name", "the third block from the bottom",
     "block_names = [name for name in get_obj_names() if 'block' in name]\n"
     "ordered_block_names = sorted(block_names, key=lambda name: get_obj_pos(name)[1])\n"
     "ret_val = ordered_block_names[2]\n"),
    ("parse_position", "the corner farthest to the green bowl",
     "bowl_pos = get_obj_pos('green bowl')\n"
     "corner_positions = get_corner_positions()\n"
     "distances = [np.linalg.norm(corner_pos - bowl_pos) for corner_pos in corner_positions]\n"
     "ret_val = corner_positions[int(np.argmax(distances))]\n"),
    ("parse_position", "a point a little to the right of the cyan bowl",
     "bowl_pos = get_obj_pos('cyan bowl')\nret_val = bowl_pos + np.array([0.1, 0.0])\n"),
    ("parse_position", "the top left corner", "ret_val = denormalize_xy([0, 1])\n"),
    ("parse_position", "the bottom side", "ret_val = denormalize_xy([0.5, 0.0])\n"),
    ("transform_shape_pts", "make it wider", "new_shape_pts = shape_pts\n"),
    ("parse_question", "is it raining", "ret_val = None\n"),
])
def test_sub_lmps_answer_from_examples_or_the_program_lines_they_stand_for(lmp, query,
                                                                            expected):
    assert ask_cap(lmp, query, OBJECTS).content == expected


def test_fgen_writes_functions_it_has_seen_and_refuses_others_explicitly():
    known = ask_cap("fgen", "names = sort_names_by_x(block_names)").content or ""
    assert known.startswith("def sort_names_by_x(names):\n") and "get_obj_pos" in known
    unknown = ask_cap("fgen", "pts = make_spiral(center, 5)").content or ""
    assert unknown.startswith("def make_spiral(") and "NotImplementedError" in unknown


@pytest.mark.parametrize(("site", "starts"), [
    ("stack_objects_in_order(object_names=order_bottom_to_top)",
     "def stack_objects_in_order(*args"),
    ("put_all_on(names=block_names, target='green bowl')", "def put_all_on(names, target):"),
    ("pts = interpolate_pts_on_line(start=start_pos, end=end_pos, n=3)",
     "def interpolate_pts_on_line(start, end, n):"),
    ("a, b = sort_names_by_x(names=block_names)", "def sort_names_by_x(names):"),
])
def test_fgen_reads_keyword_argument_call_sites(site, starts):
    assert (ask_cap("fgen", site).content or "").startswith(starts)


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


@pytest.mark.parametrize(("split", "template"), [
    ("seen_attributes_seen_instructions", "block_distance_to_bowl"),
    ("unseen_attributes_unseen_instructions", "corner_distance_to_bowl")])
def test_a_scripted_cap_episode_runs_its_sub_lmps_and_succeeds_on_the_simulator(split, template):
    from capbench.policy.api import RobotAPI
    from capbench.sim import TabletopEnv
    from capbench.tasks import Cell, build_episode, get_template

    episode = build_episode("table6", 0, Cell(split, template), 0)
    env = TabletopEnv()
    try:
        env.reset(episode.scene)
        llm = EpisodeLLM(ScriptedBackend(), episode.id)
        result = CAP.run(Brief.of(episode), RobotAPI(env), llm)
        check = get_template(template).check(episode, env.state())
    finally:
        env.close()
    assert result.status == "completed" and check.success, (result.error, check.reason)
    calls = [event.name for event in result.trace if event.kind == "llm_call"]
    sub_lmp = {"block_distance_to_bowl": "parse_obj_name",
               "corner_distance_to_bowl": "parse_position"}[template]
    assert calls[0] == "tabletop_ui" and sub_lmp in calls[1:]
    # The sub-LMP computes its answer from the scene, not from the goal it does not see
    # (parse_obj_name's code follows the scene's `objects = [...]` context line).
    ran = next(e.detail["code"] for e in result.trace if e.kind == "code" and e.name == sub_lmp)
    code = "".join(line for line in ran.splitlines(True) if not line.startswith("objects = "))
    assert "get_obj_pos(" in code
    assert str(getattr(episode.goal, "block" if sub_lmp == "parse_obj_name" else "corner")) \
        not in code

"""The strategies' behaviour: CaP's hierarchy and fgen, CoT, the agent chain, the registry,
and end to end on the simulator with the scripted model (plus cassette replay)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from capbench.core.errors import CodeProcessFailure, ConfigError, LLMError
from capbench.llm.base import LLMRequest, LLMResponse, ModelSettings, ToolCall
from capbench.policy.answers import continuation_code
from capbench.policy.base import Brief
from capbench.policy.registry import STRATEGY_NAMES, build_strategy, strategy_option_fields

HIERARCHY_CODE = """\
block_names = parse_obj_name('the blocks', f'objects = {get_obj_names()}')
target = parse_position('the top left corner')
move_all(block_names, target)
"""
FGEN_DEFS = {
    "move_all": "def move_all(names, target):\n    for name in names:\n"
                "        place_one(name, target)\n",
    "place_one": "def place_one(name, target):\n    put_first_on_second(name, target)\n",
}
TOP_LEFT = (-0.25, -0.25)


def fgen_answer(request: LLMRequest) -> str:
    query = request.messages[-1]["content"].splitlines()[-1]
    return next(src for name, src in FGEN_DEFS.items() if f"{name}(" in query)


def cap(depth: int = 2) -> Any:
    return build_strategy("cap", {"fgen_depth": depth}, ModelSettings(model="scripted"))


def callers(llm: Any) -> list[str]:
    return [call.caller for call in llm.calls]


def test_cap_runs_nested_lmps_at_run_time_and_fgen_writes_functions_recursively(
        fake_api, make_episode, role_backend, episode_llm):
    llm = episode_llm(role_backend({"tabletop_ui": HIERARCHY_CODE, "fgen": fgen_answer}))
    result = cap().run(make_episode("Put all the blocks on the top left corner"), fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("red block", TOP_LEFT), ("blue block", TOP_LEFT)]
    # fgen writes move_all, then place_one (called in move_all's body), before the program
    # runs; parse_obj_name and parse_position are asked while it runs.
    assert callers(llm) == ["tabletop_ui", "fgen", "fgen", "parse_obj_name", "parse_position"]
    kinds = Counter(event.kind for event in result.trace)
    assert kinds["llm_call"] == 5 and kinds["code"] == 5
    assert result.code is not None and result.code.startswith("objects = ['red block'")
    top = llm.calls[0].request.messages[-1]["content"]
    assert top.endswith("objects = ['red block', 'blue block', 'green bowl']\n"
                        "# Put all the blocks on the top left corner.")


@pytest.mark.parametrize(("depth", "missing"), [(1, "place_one"), (0, "move_all")])
def test_fgen_depth_bounds_the_recursion(fake_api, make_episode, role_backend, episode_llm,
                                         depth, missing):
    llm = episode_llm(role_backend({"tabletop_ui": HIERARCHY_CODE, "fgen": fgen_answer}))
    episode = make_episode("Put all the blocks on the top left corner")
    result = cap(depth).run(episode, fake_api, llm)
    assert result.status == "code_error"
    assert missing in (result.error or "")
    assert callers(llm).count("fgen") == depth
    assert fake_api.moves == []


def test_a_nested_lmp_whose_code_is_refused_makes_the_episode_rejected(
        fake_api, make_episode, role_backend, episode_llm):
    llm = episode_llm(role_backend({
        "tabletop_ui": "put_first_on_second(parse_obj_name('the red one', ''), 'green bowl')\n",
        "parse_obj_name": "import os\nret_val = os.getcwd()\n",
    }))
    result = cap().run(make_episode("Put the red block on the green bowl"), fake_api, llm)
    assert result.status == "rejected"
    assert "parse_obj_name" in (result.error or "")
    assert any(e.kind == "sandbox_error" and e.name == "parse_obj_name" for e in result.trace)


@pytest.mark.parametrize("where", ["tabletop_ui", "parse_obj_name"])
def test_a_runaway_program_times_out_even_inside_a_nested_lmp(
        fake_api, make_episode, role_backend, episode_llm, where):
    loop = "while True:\n    pass\n"
    answers = {"tabletop_ui": "name = parse_obj_name('the red one', '')\n",
               "parse_obj_name": "ret_val = 'red block'\n", where: loop}
    strategy = build_strategy("cap", {"time_limit_s": 0.3}, ModelSettings(model="scripted"))
    with pytest.raises(CodeProcessFailure) as failed:
        strategy.run(make_episode("Put the red block on the green bowl"), fake_api,
                     episode_llm(role_backend(answers)))
    assert failed.value.status == "timeout" and "0.3 s code-time budget" in failed.value.reason
    assert failed.value.trace[-1].kind == "sandbox_error"


def test_an_llm_error_inside_running_code_propagates(fake_api, make_episode, role_backend,
                                                     episode_llm):
    def fail(request: LLMRequest) -> str:
        raise LLMError("provider down")

    llm = episode_llm(role_backend({"tabletop_ui": HIERARCHY_CODE, "fgen": fgen_answer,
                                    "parse_obj_name": fail}))
    with pytest.raises(LLMError, match="provider down"):
        cap().run(make_episode("Put all the blocks on the top left corner"), fake_api, llm)


@pytest.mark.parametrize(("answer", "code"), [
    # A real small model's answer: a garbled restatement of the scene, then its code.
    ("```python\nobjects = ['brown block', 'cyan bowl', 'brown block']\n"
     "for name in objects:\n    say(name)\nobjects = ['red block']\nsay('next')\n```",
     "for name in objects:\n    say(name)\n"),
    ("objects = ['a']\nobjects = ['b']\n\n# the query.\nret_val = 1", "ret_val = 1\n"),
    ("objects = ['only context']", ""),
])
def test_context_the_model_restates_before_its_code_is_dropped(answer, code):
    found = continuation_code(answer, echoes=("objects = ['red block']", "# the query."),
                              stops=("objects = [",))
    assert found == code


def test_chat_answers_are_trimmed_to_the_continuation():
    answer = ("```python\nimport numpy as np\nobjects = ['red block']\n# stack the blocks.\n"
              "say('ok')\nobjects = ['blue block']\n# another example.\nsay('no')\n```")
    code = continuation_code(answer, echoes=("objects = ['red block']", "# stack the blocks."),
                             stops=("objects = [",))
    assert code == "say('ok')\n"


def test_cot_keeps_its_reasoning_and_runs_its_code(fake_api, make_episode, episode_llm):
    from capbench.standin import ScriptedBackend

    strategy = build_strategy("cot", {}, ModelSettings(model="scripted"))
    llm = episode_llm(ScriptedBackend())
    result = strategy.run(make_episode("Pick up the red block and place it on the green bowl"),
                          fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("red block", "green bowl")]
    assert callers(llm) == ["cot"]
    reasoning = next(e.detail["reasoning"] for e in result.trace if e.kind == "note")
    assert reasoning.startswith("Reasoning:\nObjects:") and "Plan:" in reasoning
    assert "```" not in (result.code or "")


@pytest.mark.parametrize(("answer", "moves"), [
    ("Reasoning: move it.\nCode:\nput_first_on_second('red block', 'green bowl')\n",
     [("red block", "green bowl")]),
    ("Reasoning: I am not sure what to do.", []),
])
def test_cot_without_a_fenced_block(fake_api, make_episode, role_backend, episode_llm, answer,
                                    moves):
    llm = episode_llm(role_backend({"cot": answer}))
    strategy = build_strategy("cot", {}, ModelSettings(model="scripted"))
    result = strategy.run(make_episode("Put the red block on the green bowl"), fake_api, llm)
    assert fake_api.moves == moves
    assert result.status == ("completed" if moves else "code_error")


def handoffs(result: Any) -> list[tuple[str, str]]:
    return [(e.name, e.detail["to"]) for e in result.trace if e.kind == "handoff"]


CHAIN = [("UI", "ObjectParser"), ("ObjectParser", "PositionParser"),
         ("PositionParser", "FunctionGenerator"), ("FunctionGenerator", "Executor")]


@pytest.mark.parametrize("tool_calling", [True, False])
def test_multi_agent_chain_hands_off_in_order_with_per_agent_models(
        fake_api, make_episode, episode_llm, oracle_moves, tool_calling):
    from capbench.standin import ScriptedBackend

    settings = ModelSettings(model="scripted", agent_models={"ObjectParser": "scripted-small"})
    strategy = build_strategy("multi_agent", {"tool_calling": tool_calling}, settings)
    llm = episode_llm(ScriptedBackend())
    result = strategy.run(make_episode("Put all the blocks on the top side"), fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == oracle_moves("Put all the blocks on the top side")
    assert handoffs(result) == CHAIN
    expected = ["UI", "ObjectParser", "PositionParser", "FunctionGenerator"]
    assert callers(llm) == (expected + ["Executor"] if tool_calling else expected)
    models = {call.caller: call.request.model for call in llm.calls}
    assert models["ObjectParser"] == "scripted-small" and models["UI"] == "scripted"
    assert all(bool(call.request.tools) == tool_calling for call in llm.calls)
    # The shared context reaches later agents and the program the Executor runs.
    groups = "the blocks: [name for name in get_obj_names() if 'block' in name]"
    assert f"Parsed objects: {groups}" in llm.calls[3].request.messages[0]["content"]
    assert (result.code or "").startswith(
        "parsed_objects = {'the blocks': [name for name in get_obj_names() if 'block' in name]}"
        "\npositions = {'top side': denormalize_xy([0.5, 1.0])}\n")
    # Parsing evaluated each expression against the scene and showed the agent its value.
    shown = f"Recorded:\n{groups} -> ['red block', 'blue block']"
    assert any(shown in (m.get("content") or "") for m in llm.calls[2].request.messages)


def code_writer(*codes: str) -> Any:
    """A FunctionGenerator that writes `codes` in turn (tool calls), then the last forever."""
    answers = iter(codes)
    state = {"code": codes[0]}

    def answer(request: LLMRequest) -> LLMResponse:
        state["code"] = next(answers, state["code"])
        calls = [ToolCall(id="w", name="write_code", arguments=json.dumps({"code": state["code"]})),
                 ToolCall(id="t", name="transfer_to_executor")]
        return LLMResponse(content=None, tool_calls=calls, model="fake")
    return answer


BAD = "put_first_on_second('purple block', 'green bowl')\n"
GOOD = "put_first_on_second('blue block', 'green bowl')\n"


def test_the_executor_sends_errors_back_for_repair(fake_api, make_episode, role_backend,
                                                   episode_llm):
    llm = episode_llm(role_backend({"FunctionGenerator": code_writer(BAD, GOOD)}))
    strategy = build_strategy("multi_agent", {"max_repairs": 2}, ModelSettings(model="scripted"))
    result = strategy.run(make_episode("Put the blue block in the green bowl"), fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("blue block", "green bowl")]
    assert ("Executor", "FunctionGenerator") in handoffs(result)
    errors = [e for e in result.trace if e.kind == "sandbox_error"]
    assert len(errors) == 1 and "purple block" in errors[0].detail["error"]
    repair_prompt = llm.calls[callers(llm).index("FunctionGenerator", 4)].request.messages
    assert "purple block" in repair_prompt[0]["content"]  # the error is in the shared context


@pytest.mark.parametrize("tool_calling", [True, False])
def test_repairs_are_bounded(fake_api, make_episode, role_backend, episode_llm, tool_calling):
    writer = code_writer(BAD)
    answers: dict[str, Any] = {"FunctionGenerator": writer}
    if not tool_calling:
        answers["FunctionGenerator"] = lambda request: json.dumps({"code": BAD})
    llm = episode_llm(role_backend(answers))
    strategy = build_strategy("multi_agent", {"max_repairs": 1, "tool_calling": tool_calling},
                              ModelSettings(model="scripted"))
    result = strategy.run(make_episode("Put the blue block in the green bowl"), fake_api, llm)
    assert result.status == "code_error"
    runs = [e for e in result.trace if e.kind == "code" and e.name == "Executor"]
    assert len(runs) == 2  # the first run and one repair
    assert callers(llm).count("FunctionGenerator") == 2


def test_parsers_see_their_errors_and_cannot_act(fake_api, make_episode, role_backend,
                                                 episode_llm):
    attempts = iter([{"target": "'purple block'"},
                     {"target": "put_first_on_second('red block', 'green bowl')"},
                     {"the red block": "'red block'"}])

    def parser(request: LLMRequest) -> LLMResponse:
        args = next(attempts)
        calls = [ToolCall(id="p", name="parse_objects", arguments=json.dumps({"objects": args}))]
        if "the red block" in args:
            calls.append(ToolCall(id="t", name="transfer_to_position_parser"))
        return LLMResponse(content=None, tool_calls=calls, model="fake")

    llm = episode_llm(role_backend({"ObjectParser": parser}))
    strategy = build_strategy("multi_agent", {}, ModelSettings(model="scripted"))
    result = strategy.run(make_episode("Pick up the red block and place it on the green bowl"),
                          fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == [("red block", "green bowl")]  # parsing moved nothing
    replies = [m["content"] for m in llm.calls[3].request.messages if m["role"] == "tool"]
    assert "not objects of the scene: ['purple block']" in replies[1]
    assert "put_first_on_second" in replies[2] and replies[2].startswith("error:")
    assert callers(llm).count("ObjectParser") == 3
    assert (result.code or "").startswith("parsed_objects = {'the red block': 'red block'}")


def test_registry_builds_every_strategy_and_explains_bad_options():
    settings = ModelSettings(model="scripted")
    for name in STRATEGY_NAMES:
        assert build_strategy(name, {}, settings).name == name
        assert "time_limit_s" in strategy_option_fields(name)
    assert set(strategy_option_fields("multi_agent")) >= {"tool_calling", "max_repairs"}
    with pytest.raises(ConfigError, match=r"strategy\.options\.max_repairs: .*greater"):
        build_strategy("multi_agent", {"max_repairs": -1}, settings)
    with pytest.raises(ConfigError, match=r"strategy\.options\.fgen: not an option of 'cap' "
                                          r"\(valid: .*fgen_depth"):
        build_strategy("cap", {"fgen": 1}, settings)
    with pytest.raises(ConfigError, match="unknown strategy 'caps'"):
        build_strategy("caps", {}, settings)
    with pytest.raises(ConfigError, match="needs a model"):
        build_strategy("cot", {}, None)
    with pytest.raises(ConfigError, match="prompt_dir"):
        build_strategy("cap", {"prompt_dir": "/nonexistent"}, settings)


# ---- end to end on the simulator ---------------------------------------------------------

def run_cells(strategy_name: str, options: dict[str, Any], backend: Any,
              cells: list[Any]) -> dict[str, tuple[str, str | None]]:
    """Episode id -> (outcome, code) for episode 0 of each cell, on the real simulator."""
    from capbench.llm.base import EpisodeLLM
    from capbench.policy.api import RobotAPI
    from capbench.sim import TabletopEnv
    from capbench.tasks import build_episode, get_template

    strategy = build_strategy(strategy_name, options, ModelSettings(model="scripted"))
    env = TabletopEnv()
    outcomes = {}
    try:
        for cell in cells:
            episode = build_episode("table6", 0, cell, 0)
            env.reset(episode.scene)
            result = strategy.run(Brief.of(episode), RobotAPI(env), EpisodeLLM(backend, episode.id))
            outcome = result.status
            if outcome == "completed":
                check = get_template(episode.template).check(episode, env.state())
                outcome = "success" if check.success else f"failure: {check.reason}"
            outcomes[episode.id] = (outcome, result.code)
    finally:
        env.close()
    return outcomes


@pytest.mark.slow
@pytest.mark.timeout(900)  # 22 episodes on the simulator; minutes on a loaded 2-core machine
@pytest.mark.parametrize(("strategy", "options", "tool_calls"), [
    ("cap", {}, True), ("cap", {"fewshot": "turns", "api_doc": True}, True), ("cot", {}, True),
    ("multi_agent", {}, True), ("multi_agent", {"tool_calling": False}, True),
    ("multi_agent", {}, False)])
def test_scripted_model_solves_every_table6_template(strategy, options, tool_calls):
    """Episode 0 of every cell; the simulator is deterministic, so every one succeeds, every
    time (`tool_calls=False`: a model that answers in text, through implicit handoffs)."""
    from capbench.standin import ScriptedBackend
    from capbench.tasks import SUITES

    outcomes = run_cells(strategy, options, ScriptedBackend(tool_calls=tool_calls),
                         SUITES["table6"])
    assert len(outcomes) == 22
    assert {k: v[0] for k, v in outcomes.items() if v[0] != "success"} == {}


@pytest.mark.slow
def test_replaying_a_recorded_cassette_reproduces_the_outcomes(tmp_path: Path):
    from capbench.llm.cassette import RecordingBackend, ReplayBackend
    from capbench.standin import ScriptedBackend
    from capbench.tasks import SUITES

    cells = SUITES["fig2"][:3]
    cassette = tmp_path / "cassette.jsonl"
    for strategy in ("cap", "multi_agent"):
        recorded = run_cells(strategy, {}, RecordingBackend(ScriptedBackend(), cassette), cells)
        replayed = run_cells(strategy, {}, ReplayBackend(cassette), cells)
        assert replayed == recorded and len(recorded) == 3
        assert all(code for _, code in recorded.values())

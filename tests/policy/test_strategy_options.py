"""What a strategy is told is a setting: `api_doc` and cap's `fewshot`, in the prompts, in
the run label, and in the ablation configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from capbench.llm.base import ModelSettings
from capbench.policy.lmp import split_examples
from capbench.policy.registry import build_strategy, strategy_label
from capbench.run.config import config_diff, load_config
from capbench.standin import ScriptedBackend

REPO = Path(__file__).resolve().parents[2]
SETTINGS = ModelSettings(model="scripted")


@pytest.mark.parametrize(("name", "options", "label"), [
    ("oracle", {}, "oracle"),
    ("cap", {}, "cap (no api_doc, fewshot script)"),
    ("cap", {"api_doc": True, "fewshot": "turns"}, "cap (api_doc, fewshot turns)"),
    ("cot", {}, "cot (api_doc)"),
    ("cot", {"api_doc": False}, "cot (no api_doc)"),
    ("multi_agent", {}, "multi_agent (api_doc)"),
    ("multi_agent", {"tool_calling": False, "api_doc": False},
     "multi_agent (no api_doc, no tools)"),
])
def test_the_label_names_what_the_strategy_is_told(name, options, label):
    assert strategy_label(name, options) == label


def test_the_ablation_pair_differs_only_in_api_doc():
    off, on = (load_config(REPO / f"configs/ablations/cap_api_doc_{v}_gpt-4o.yaml")
               for v in ("off", "on"))
    assert config_diff(off.resolved(), on.resolved()) == [
        "name: 'ablation_cap_api_doc_off_gpt-4o' -> 'ablation_cap_api_doc_on_gpt-4o'",
        "strategy.options.api_doc: False -> True"]
    assert (off.label, on.label) == ("cap (no api_doc, fewshot script) · openai/gpt-4o",
                                     "cap (api_doc, fewshot script) · openai/gpt-4o")


def test_a_bad_fewshot_value_names_the_field_and_the_choices():
    from capbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match=r"strategy\.options\.fewshot: .*'script' or 'turns'"):
        build_strategy("cap", {"fewshot": "chat"}, SETTINGS)


def test_turns_send_each_example_as_a_user_assistant_pair():
    script = build_strategy("cap", {}, SETTINGS).prompts
    turns = build_strategy("cap", {"fewshot": "turns"}, SETTINGS).prompts
    context = "objects = ['red block', 'green bowl']"
    for name, spec in turns.specs.items():
        messages = spec.messages(turns.systems[name], "stack the blocks", context)
        roles = [m["role"] for m in messages]
        pairs = (len(messages) - 2) // 2
        assert roles == ["system", *["user", "assistant"] * pairs, "user"], name
        header, found = split_examples(spec.prompt, include_context=spec.include_context,
                                       query_prefix=spec.query_prefix)
        assert pairs == len(found) == sum(line.startswith(spec.query_prefix)
                                          for line in spec.prompt.splitlines()), name
        system = messages[0]["content"]
        assert header in system and "{imports}" not in system and header.startswith("import")
        assert messages[-1]["content"] == (f"{context}\n" if spec.include_context else "") + \
            spec.query_line("stack the blocks")
        # Every line of the script but blank ones is in exactly one place.
        sent = [line for m in messages[1:-1] for line in m["content"].splitlines()
                if line.strip()]
        assert sent == [line for line in spec.prompt.splitlines()
                        if line.strip() and line not in header.splitlines()], name
        # The script form is untouched: one user message, the query at its end.
        whole = script.specs[name].messages(script.systems[name], "stack the blocks", context)
        assert [m["role"] for m in whole] == ["system", "user"]
        assert whole[1]["content"].startswith(spec.prompt.rstrip("\n"))


def test_the_first_tabletop_example_becomes_the_first_turn():
    spec = build_strategy("cap", {"fewshot": "turns"}, SETTINGS).prompts.specs["tabletop_ui"]
    messages = spec.messages("system {imports}", "q", "objects = []")
    assert messages[1] == {"role": "user", "content": (
        "objects = ['green block', 'blue block', 'yellow bowl', 'red block', 'orange bowl']\n"
        "# put the green block on the yellow bowl.")}
    assert messages[2] == {"role": "assistant", "content": (
        "say('Ok - putting the green block on the yellow bowl')\n"
        "put_first_on_second('green block', 'yellow bowl')\n")}


@pytest.mark.parametrize("options", [{"fewshot": "turns"}, {"api_doc": True},
                                     {"fewshot": "turns", "api_doc": True}])
def test_the_scripted_model_answers_every_cap_form(fake_api, make_episode, episode_llm,
                                                   oracle_moves, options):
    instruction = "Pick up the block to the left of the green bowl and place it on the top side"
    strategy = build_strategy("cap", options, SETTINGS)
    llm = episode_llm(ScriptedBackend())
    episode = make_episode(instruction, template="block_direction_of_bowl",
                           attributes={"direction": "left", "bowl": "green bowl",
                                       "place": "top side"})
    result = strategy.run(episode, fake_api, llm)
    assert result.status == "completed", result.error
    assert fake_api.moves == oracle_moves(instruction)
    # The sub-LMPs were asked at run time, and answered from their few-shot turns.
    assert [c.caller for c in llm.calls] == ["tabletop_ui", "parse_obj_name", "parse_position"]

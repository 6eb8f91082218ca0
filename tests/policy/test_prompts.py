"""The prompt files: they load and their few-shot code is Python in CaP's format."""

from __future__ import annotations

import ast

import numpy as np
import pytest

from capbench.policy.lmp import DEFAULT_PROMPT_DIR, load_prompt
from capbench.policy.strategies.cap import PROMPT_FILES, CapPrompts
from capbench.policy.strategies.multi_agent import ChainPrompts

# That no prompt or tool a model sees mentions an unseen attribute is checked by the
# contamination scan's own tests (tests/run/test_contamination.py), with the same rules
# `capbench validate` applies to a user's prompt folder.


API_DOC_LINE = "The robot API (positions are numpy arrays"


@pytest.mark.parametrize("api_doc", [True, False])
@pytest.mark.parametrize("fewshot", ["script", "turns"])
def test_every_prompt_loads_with_its_includes_resolved(api_doc: bool, fewshot: str):
    cap = CapPrompts.load(DEFAULT_PROMPT_DIR, api_doc=api_doc, fewshot=fewshot)
    chain = ChainPrompts.load(DEFAULT_PROMPT_DIR, api_doc=api_doc)
    cot = load_prompt(DEFAULT_PROMPT_DIR, "cot/system.txt", api_doc=api_doc)
    texts = [*(s.prompt for s in cap.specs.values()), *cap.systems.values(),
             *chain.instructions.values(), chain.context, chain.no_tools, cot]
    assert all(text.strip() and "@include" not in text and "@api_doc" not in text
               for text in texts)
    assert set(cap.specs) == set(PROMPT_FILES)
    # The API description reaches every cap LMP, the CoT prompt and the agents that write
    # code exactly when the option is on, and nothing else carries it.
    told = [*cap.systems.values(), cot, chain.instructions["FunctionGenerator"],
            chain.instructions["PositionParser"]]
    assert all((API_DOC_LINE in text) == api_doc for text in told)
    assert not any(API_DOC_LINE in text for text in (
        *(s.prompt for s in cap.specs.values()), chain.instructions["UI"], chain.context))


def test_api_doc_is_off_for_cap_and_on_for_the_others_by_default():
    from capbench.llm.base import ModelSettings
    from capbench.policy.registry import build_strategy

    settings = ModelSettings(model="m")
    systems = {
        "cap": build_strategy("cap", {}, settings).prompts.systems["tabletop_ui"],
        "cot": build_strategy("cot", {}, settings).system,
        "multi_agent": build_strategy("multi_agent", {}, settings).prompts
        .instructions["FunctionGenerator"],
    }
    assert {name: API_DOC_LINE in text for name, text in systems.items()} == {
        "cap": False, "cot": True, "multi_agent": True}
    flipped = build_strategy("cap", {"api_doc": True}, settings).prompts.systems["fgen"]
    assert API_DOC_LINE in flipped


@pytest.mark.parametrize("name", PROMPT_FILES)
def test_cap_prompts_are_python_in_caps_format(name: str):
    text = load_prompt(DEFAULT_PROMPT_DIR, f"cap/{name}.txt", api_doc=False)
    ast.parse(text)  # the few-shot examples are valid code
    queries = [line for line in text.splitlines() if line.startswith("# ")]
    assert len(queries) >= 6 and all(q.endswith(".") for q in queries)
    if name in ("tabletop_ui", "parse_obj_name", "parse_question"):  # they take the scene
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.startswith("# "):
                assert lines[i - 1].startswith("objects = ["), line
    if name == "fgen":
        assert all(q.startswith("# define function: ") for q in queries)


def few_shot_examples(text: str) -> list[tuple[str, str]]:
    """(query line, code) of each example: a `# query.` line and the code after it, with
    the example's `objects = [...]` line (if any) first, as the LMP would run it."""
    examples: list[tuple[str, list[str]]] = []
    objects = ""
    for line in text.splitlines():
        if line.startswith("objects = ["):
            objects = line
        elif line.startswith("# "):
            examples.append((line, [objects] if objects else []))
        elif examples and line.strip() and not line.startswith(("import ", "from ")):
            examples[-1][1].append(line)
    return [(query, "\n".join(code) + "\n") for query, code in examples]


@pytest.mark.parametrize("name", ["parse_obj_name", "parse_position", "parse_question",
                                  "transform_shape_pts"])
def test_cap_few_shot_examples_run_and_return(name: str, api_with_every_seen_object):
    from capbench.isolation.check import execute

    examples = few_shot_examples(
        load_prompt(DEFAULT_PROMPT_DIR, f"cap/{name}.txt", api_doc=False))
    returned = "new_shape_pts" if name == "transform_shape_pts" else "ret_val"
    for query, code in examples:
        namespace = api_with_every_seen_object.namespace()
        namespace["shape_pts"] = np.array([[0.0, -0.4], [0.1, -0.4], [0.1, -0.5]])
        result = execute(code, namespace)
        assert result.status == "completed", (query, result.error)
        assert namespace.get(returned) is not None, query

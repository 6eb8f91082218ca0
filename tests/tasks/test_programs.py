"""Oracle programs and instruction parsing, without physics.

The programs run against `KinematicAPI` (teleporting objects) on every sampled episode
and must satisfy the checker; statically they must be code the sandbox accepts.
"""

from __future__ import annotations

import ast
import builtins

import pytest

from capbench.core.errors import ConfigError
from capbench.isolation.check import execute
from capbench.tasks import TEMPLATES, build_episodes, get_template, match_instruction

from .helpers import KinematicAPI

EPISODES = build_episodes("table6", 0, 10)
API_NAMES = {
    "get_obj_names", "get_obj_pos", "is_obj_visible", "get_bbox", "get_color", "denormalize_xy",
    "get_corner_positions", "get_side_positions", "get_corner_name", "get_side_name",
    "put_first_on_second", "get_robot_pos", "goto_pos", "say", "np",
}
SAFE_BUILTINS = {
    "len", "range", "min", "max", "sorted", "enumerate", "zip", "abs", "list", "dict", "float",
    "int", "str", "print", "sum", "round", "any", "all", "tuple", "set", "reversed",
}
FORBIDDEN_CALLS = {"exec", "eval", "compile", "open", "getattr", "setattr", "globals", "locals",
                   "vars", "input", "breakpoint", "__import__"}


@pytest.mark.parametrize("episode", EPISODES, ids=lambda e: e.id)
def test_oracle_solves_episode_kinematically(episode):
    """Through the real sandbox (AST checks, builtins whitelist, numpy facade)."""
    api = KinematicAPI(episode.scene)
    template = get_template(episode.template)
    run = execute(template.program(episode.attributes), api.namespace())
    assert run.status == "completed", run.error
    result = template.check(episode, api.state())
    assert result.success, result.reason
    assert result.disturbed == ()
    assert api.actions <= 20


@pytest.mark.parametrize("episode", EPISODES[::10], ids=lambda e: e.template)
def test_program_is_plain_sandboxable_code(episode):
    code = get_template(episode.template).program(episode.attributes)
    tree = ast.parse(code)
    assigned = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)
                and isinstance(n.ctx, ast.Store)}
    assigned |= {a.arg for n in ast.walk(tree) if isinstance(n, ast.Lambda) for a in n.args.args}
    for node in ast.walk(tree):
        assert not isinstance(node, ast.Import | ast.ImportFrom), "imports"
        if isinstance(node, ast.Attribute):
            assert not node.attr.startswith("_"), node.attr
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            assert not node.id.startswith("_")
            assert node.id not in FORBIDDEN_CALLS
            assert node.id in API_NAMES | SAFE_BUILTINS | assigned, f"unknown name {node.id}"
            if node.id in SAFE_BUILTINS:
                assert hasattr(builtins, node.id)
    assert "goal" not in code


@pytest.mark.parametrize("episode", EPISODES, ids=lambda e: e.id)
def test_parse_recovers_attributes_and_template(episode):
    template = get_template(episode.template)
    assert template.parse(episode.instruction) == dict(episode.attributes)
    assert template.parse(episode.instruction.lower() + ".") == dict(episode.attributes)
    matched, attributes = match_instruction(episode.instruction)
    assert matched.id == episode.template and attributes == dict(episode.attributes)


def test_parse_rejects_other_wordings_and_values():
    pick_place = TEMPLATES["pick_place"]
    assert pick_place.parse("Pick up the red block and place it on the blue bowl") == {
        "block": "red block", "target": "blue bowl"}
    assert pick_place.parse("Pick up the magenta block and place it on the blue bowl") is None
    assert pick_place.parse("Grab the red block and place it on the blue bowl") is None
    assert TEMPLATES["line"].parse("Put all the blocks in a curvy line") is None
    assert TEMPLATES["all_on_location"].parse("Put all the blocks on the right side") == {
        "place": "right side"}  # valid words beyond the sampled vocabulary still parse
    assert match_instruction("Make me a sandwich") is None


def test_registry_ids_and_flags():
    with pytest.raises(ConfigError, match="valid templates: pick_place, stack_all"):
        get_template("pick_and_place")
    assert len(TEMPLATES) == 14
    assert sum(t.seen_instruction for t in TEMPLATES.values()) == 8
    for template_id, template in TEMPLATES.items():
        assert template.id == template_id

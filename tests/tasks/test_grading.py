"""Strict grading and failure kinds: a lazy policy that moves every block fails strictly and
passes leniently; each kind of failure is told apart on hand-built final states."""

from __future__ import annotations

import numpy as np
import pytest

from capbench.isolation.check import execute
from capbench.tasks import SUITES, build_episodes, get_template
from capbench.tasks.grading import FAILURE_KINDS, MODEL_LIMIT, classify_policy, error_type_of
from capbench.tasks.vocab import PLACE_POSITIONS, SEEN_SEEN, UNSEEN_SEEN, UNSEEN_UNSEEN

from .helpers import KinematicAPI, find_episode, state_from, xy_of

# Templates whose instruction asks to move exactly one block.
ONE_BLOCK = ("pick_place", "block_direction_of_bowl", "block_distance_to_bowl",
             "nth_block_from_direction", "magnitude_direction_of_bowl", "corner_distance_to_bowl")
ONE_BLOCK_CELLS = [c for c in SUITES["table6"] if c.template in ONE_BLOCK]
# The lazy program of the issue: every block to the named place, so the right one is there too.
LAZY_ALL_TO_PLACE = """block_names = [name for name in get_obj_names() if 'block' in name]
for name in block_names:
    put_first_on_second(name, place_pos)
"""


class LazyAPI(KinematicAPI):
    """Whatever block the program moves, every other block follows it to the same target."""

    def put_first_on_second(self, obj, target):
        super().put_first_on_second(obj, target)
        for name, kind in self.kinds.items():
            if kind == "block" and name != obj and not (isinstance(target, str)
                                                        and name == target):
                super().put_first_on_second(name, target)


def lazy_final(episode):
    template = get_template(episode.template)
    if "place" in episode.attributes:  # the relation templates: skip the relation entirely
        api = KinematicAPI(episode.scene)
        place = np.asarray(PLACE_POSITIONS[episode.attributes["place"]])
        namespace = {**api.namespace(), "place_pos": place}
        code = LAZY_ALL_TO_PLACE
    else:  # the block is named: move it as asked, and every other block with it
        api = LazyAPI(episode.scene)
        namespace = api.namespace()
        code = template.program(episode.attributes)
    run = execute(code, namespace)
    assert run.status == "completed", run.error
    return api.state()


@pytest.mark.parametrize("cell", ONE_BLOCK_CELLS, ids=lambda c: f"{c.split}/{c.template}")
def test_lazy_all_blocks_policy_fails_strict_and_passes_lenient(cell):
    template = get_template(cell.template)
    judged = 0
    for episode in build_episodes("table6", 0, 20, [cell]):
        spare = set(episode.scene.names("block")) - set(template.movers(episode.goal))
        if not spare - {episode.attributes.get("target")}:
            continue  # no block but the one to move (and its target): nothing else to move
        result = template.check(episode, lazy_final(episode))
        assert result.lenient, f"{episode.id}: {result.reason}"
        assert not result.success and result.kind == "collateral", episode.id
        assert result.disturbed, episode.id
        judged += 1
    assert judged >= 5


def judge(episode, moves):
    return get_template(episode.template).check(episode, state_from(episode.scene, moves))


def test_failure_kinds_of_a_one_block_template():
    ep = find_episode(UNSEEN_SEEN, "block_direction_of_bowl")
    place = PLACE_POSITIONS[ep.goal.place]
    other = next(b for b in ep.scene.names("block") if b != ep.goal.block)
    far = "top left corner" if "bottom" in ep.goal.place else "bottom right corner"
    ox, oy = xy_of(ep, other)
    assert judge(ep, {}).kind == "no_action"
    assert judge(ep, {other: place}).kind == "wrong_object"
    assert judge(ep, {ep.goal.block: PLACE_POSITIONS[far]}).kind == "wrong_place"
    # The right block elsewhere and another one at the place: that one is the mistake.
    assert judge(ep, {ep.goal.block: PLACE_POSITIONS[far], other: place}).kind == "wrong_object"
    # The right block elsewhere and another knocked aside: still the wrong place.
    knocked = {ep.goal.block: PLACE_POSITIONS[far], other: (ox + 0.05, oy)}
    assert judge(ep, knocked).kind == "wrong_place"
    collateral = judge(ep, {ep.goal.block: place, other: (ox + 0.05, oy)})
    assert (collateral.kind, collateral.lenient, collateral.success) == ("collateral", True, False)
    right = judge(ep, {ep.goal.block: place})
    assert (right.kind, right.success) == (None, True)


def test_partly_done_is_told_from_wrong_place():
    ep = find_episode(SEEN_SEEN, "all_on_location", lambda e: len(e.goal.blocks) >= 2)
    place = PLACE_POSITIONS[ep.goal.place]
    first, *rest = ep.goal.blocks
    assert judge(ep, {first: place}).kind == "partial"
    assert judge(ep, {first: (0.0, -0.8)}).kind == "wrong_place"
    ep = find_episode(SEEN_SEEN, "stack_all", lambda e: len(e.goal.blocks) >= 3)
    a, b, *_ = ep.goal.blocks
    assert judge(ep, {b: (*xy_of(ep, a), 0.06)}).kind == "partial"  # two of three stacked
    ep = find_episode(UNSEEN_UNSEEN, "mismatched_bowls")
    blocks = ep.goal.blocks
    into_next = tuple(xy_of(ep, blocks[1].replace("block", "bowl")))
    assert judge(ep, {blocks[0]: into_next}).kind == "partial"


@pytest.mark.parametrize(("status", "code", "error", "expected"), [
    ("code_error", "x", "NameError: name 'objects' is not defined (line 1)",
     ("code_error", "NameError")),
    ("code_error", "x", "parse_obj_name: UnknownObjectError: no object 'pink block'",
     ("code_error", "UnknownObjectError")),
    ("code_error", "x", "WorkspaceError: (0.9, 0.0) is outside the workspace",
     ("code_error", "WorkspaceError")),
    ("code_error", "x", "its code did not set ret_val", ("code_error", None)),
    ("code_error", None, "the answer held no code block", ("no_action", None)),
    ("completed", None, "the agents wrote no code", ("no_action", None)),
    ("rejected", "x", "line 1: import is not allowed", ("refused", None)),
    ("timeout", "x", "the code ran longer than 30 s", ("timeout", None)),
    ("completed", "x", None, (None, None)),  # the checker decides
])
def test_failure_kinds_of_code_that_did_not_complete(status, code, error, expected):
    assert classify_policy(status, code, error) == expected


def test_error_type_needs_an_exception_name():
    assert error_type_of("KeyError: 'x'") == "KeyError"
    assert error_type_of("ZeroDivisionError: division by zero") == "ZeroDivisionError"
    assert error_type_of("the Executor gave up") is None
    assert error_type_of(None) is None


def test_every_failure_kind_is_reachable():
    """The closed set has no dead member: each kind comes out of one of the paths above."""
    ep = find_episode(UNSEEN_SEEN, "block_direction_of_bowl")
    other = next(b for b in ep.scene.names("block") if b != ep.goal.block)
    place = PLACE_POSITIONS[ep.goal.place]
    ox, oy = xy_of(ep, other)
    states = [{}, {other: place}, {ep.goal.block: (0.0, -0.8)},
              {ep.goal.block: place, other: (ox + 0.05, oy)}]
    kinds = {judge(ep, moves).kind for moves in states}
    multi = find_episode(SEEN_SEEN, "all_on_location", lambda e: len(e.goal.blocks) >= 2)
    kinds.add(judge(multi, {multi.goal.blocks[0]: PLACE_POSITIONS[multi.goal.place]}).kind)
    kinds |= {classify_policy(s, "x", "NameError: x")[0]
              for s in ("code_error", "rejected", "timeout")}
    kinds.add(MODEL_LIMIT)  # the episode runner's: tests/policy/test_model_limits.py
    assert kinds == set(FAILURE_KINDS)

"""Checkers on hand-built final states: the right answer passes, typical near misses fail."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from capbench.core.scene import CORNERS, SIDES, SceneState
from capbench.tasks import get_template
from capbench.tasks.templates.line import LineGoal
from capbench.tasks.templates.magnitude_direction_of_bowl import OffsetGoal
from capbench.tasks.vocab import (
    DIRECTION_VECTORS,
    PLACE_POSITIONS,
    SEEN_SEEN,
    UNSEEN_SEEN,
    UNSEEN_UNSEEN,
)

from .helpers import find_episode, state_from, xy_of

H = 0.04  # block height


def judge(episode, moves):
    return get_template(episode.template).check(episode, state_from(episode.scene, moves))


def other_place(place):
    """A named place far from `place` (top places map to a bottom one and back)."""
    return "bottom right corner" if "top" in place or place == "left side" else "top left corner"


def test_pick_place_onto_bowl_and_block():
    ep = find_episode(SEEN_SEEN, "pick_place", lambda e: e.goal.target.endswith("bowl"))
    block, bowl = ep.goal.block, ep.goal.target
    bx, by = xy_of(ep, bowl)
    assert judge(ep, {block: (bx + 0.02, by)}).success
    assert not judge(ep, {block: (bx + 0.07, by)}).success  # beside the bowl
    other = next(n for n in ep.scene.names("block") if n != block)
    assert not judge(ep, {other: (bx, by)}).success  # wrong block

    ep = find_episode(SEEN_SEEN, "pick_place", lambda e: e.goal.target.endswith("block"))
    block, target = ep.goal.block, ep.goal.target
    tx, ty = xy_of(ep, target)
    assert judge(ep, {block: (tx + 0.01, ty, 0.02 + H)}).success
    assert not judge(ep, {block: (tx + 0.04, ty, 0.02 + H)}).success  # hanging off
    assert not judge(ep, {block: (tx + 0.05, ty, 0.02)}).success  # fell beside it


def tower_moves(blocks, x, y):
    return {b: (x, y, 0.02 + H * i) for i, b in enumerate(blocks)}


def test_stack_all():
    ep = find_episode(SEEN_SEEN, "stack_all", lambda e: len(e.goal.blocks) >= 3)
    blocks = ep.goal.blocks
    x, y = xy_of(ep, blocks[0])
    assert judge(ep, tower_moves(blocks, x, y)).success
    fallen = tower_moves(blocks, x, y)
    fallen[blocks[-1]] = (x + 0.06, y, 0.02)  # the top block fell off
    result = judge(ep, fallen)
    assert not result.success and "no tower" in result.reason
    floating = {b: (x, y, 0.05 + H * i) for i, b in enumerate(blocks)}
    assert not judge(ep, floating).success  # not standing on the table


def test_all_on_location():
    ep = find_episode(SEEN_SEEN, "all_on_location", lambda e: len(e.goal.blocks) >= 2)
    px, py = PLACE_POSITIONS[ep.goal.place]
    offsets = [(0.03, 0.0), (-0.03, 0.0), (0.0, 0.03), (0.0, -0.03)]
    right = {b: (px + dx, py + dy) for b, (dx, dy) in zip(ep.goal.blocks, offsets, strict=False)}
    assert judge(ep, right).success
    wrong = dict(right)
    wx, wy = PLACE_POSITIONS[other_place(ep.goal.place)]
    wrong[ep.goal.blocks[0]] = (wx, wy)
    assert not judge(ep, wrong).success  # one block at the wrong corner/side
    left_behind = {b: right[b] for b in ep.goal.blocks[1:]}
    assert not judge(ep, left_behind).success


def test_all_in_bowl():
    ep = find_episode(SEEN_SEEN, "all_in_bowl")
    bx, by = xy_of(ep, ep.goal.bowl)
    right = {b: (bx + 0.03 * np.cos(i * 2), by + 0.03 * np.sin(i * 2))
             for i, b in enumerate(ep.goal.blocks)}
    assert judge(ep, right).success
    near_miss = dict(right)
    near_miss[ep.goal.blocks[-1]] = (bx + 0.065, by)
    assert not judge(ep, near_miss).success


def test_matching_bowls():
    ep = find_episode(SEEN_SEEN, "matching_bowls")
    right = {block: tuple(xy_of(ep, bowl)) for block, bowl in ep.goal.pairs}
    assert judge(ep, right).success
    (b1, w1), (b2, w2) = ep.goal.pairs[:2]
    swapped = dict(right, **{b1: tuple(xy_of(ep, w2)), b2: tuple(xy_of(ep, w1))})
    assert not judge(ep, swapped).success


@pytest.mark.parametrize(
    "template", ["block_direction_of_bowl", "block_distance_to_bowl", "nth_block_from_direction"]
)
def test_pick_resolved_block_to_place(template):
    ep = find_episode(UNSEEN_SEEN, template, lambda e: len(e.scene.names("block")) >= 2)
    px, py = PLACE_POSITIONS[ep.goal.place]
    assert judge(ep, {ep.goal.block: (px + 0.05, py)}).success
    wrong_block = next(b for b in ep.scene.names("block") if b != ep.goal.block)
    assert not judge(ep, {wrong_block: (px, py)}).success
    wx, wy = PLACE_POSITIONS[other_place(ep.goal.place)]
    assert not judge(ep, {ep.goal.block: (wx, wy)}).success  # wrong corner/side
    assert not judge(ep, {ep.goal.block: (px + 0.09, py)}).success  # just outside


def test_different_corners():
    ep = find_episode(UNSEEN_UNSEEN, "different_corners", lambda e: len(e.goal.blocks) >= 3)
    corners = list(CORNERS.values())
    right = {b: corners[i] for i, b in enumerate(ep.goal.blocks)}
    assert judge(ep, right).success
    shared = dict(right, **{ep.goal.blocks[1]: (corners[0][0] + 0.05, corners[0][1])})
    result = judge(ep, shared)
    assert not result.success and "share" in result.reason
    at_side = dict(right, **{ep.goal.blocks[0]: SIDES["top side"]})
    assert not judge(ep, at_side).success


def test_mismatched_bowls():
    ep = find_episode(UNSEEN_UNSEEN, "mismatched_bowls")
    blocks = ep.goal.blocks
    rotated = {b: tuple(xy_of(ep, blocks[(i + 1) % len(blocks)].replace("block", "bowl")))
               for i, b in enumerate(blocks)}
    assert judge(ep, rotated).success
    matched = {b: tuple(xy_of(ep, b.replace("block", "bowl"))) for b in blocks}
    result = judge(ep, matched)
    assert not result.success and "matches its colour" in result.reason
    outside = dict(rotated, **{blocks[0]: (0.0, -0.8)})
    assert not judge(ep, outside).success
    # One block per bowl: two blocks sharing a bowl of another colour do not count.
    other = next(b for b in ep.goal.bowls if b.split()[0] not in (blocks[0].split()[0],
                                                                  blocks[1].split()[0]))
    shared = dict(rotated, **{blocks[0]: tuple(xy_of(ep, other)),
                              blocks[1]: tuple(xy_of(ep, other) + 0.01)})
    result = judge(ep, shared)
    assert not result.success and "share" in result.reason


def test_stack_on_location():
    ep = find_episode(UNSEEN_UNSEEN, "stack_on_location", lambda e: len(e.goal.blocks) >= 3)
    px, py = PLACE_POSITIONS[ep.goal.place]
    assert judge(ep, tower_moves(ep.goal.blocks, px, py)).success
    wx, wy = PLACE_POSITIONS[other_place(ep.goal.place)]
    assert not judge(ep, tower_moves(ep.goal.blocks, wx, wy)).success  # wrong place
    fallen = tower_moves(ep.goal.blocks, px, py)
    fallen[ep.goal.blocks[-1]] = (px + 0.05, py, 0.02)
    assert not judge(ep, fallen).success  # fell, though still near the place


def offset_from_bowl(ep, distance, angle_deg=0.0):
    vx, vy = DIRECTION_VECTORS[ep.goal.direction]
    a = np.radians(angle_deg)
    rotated = np.array([vx * np.cos(a) - vy * np.sin(a), vx * np.sin(a) + vy * np.cos(a)])
    return tuple(xy_of(ep, ep.goal.bowl) + distance * rotated)


def test_magnitude_a_lot():
    ep = find_episode(UNSEEN_UNSEEN, "magnitude_direction_of_bowl")
    assert ep.goal.magnitude == "a lot"
    assert judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.25)}).success
    assert judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.22, angle_deg=25)}).success
    result = judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.10)})  # only a little
    assert not result.success and "not a lot" in result.reason
    # Pushed on to the table's edge: too far to be "a lot".
    assert judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.30)}).success
    result = judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.40)})
    assert not result.success and "not a lot" in result.reason
    assert not judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.25, angle_deg=40)}).success
    assert not judge(ep, {ep.goal.block: offset_from_bowl(ep, 0.25, angle_deg=180)}).success


def test_magnitude_a_little():
    template = get_template("magnitude_direction_of_bowl")
    ep = find_episode(SEEN_SEEN, "pick_place")  # any scene; the goal is built by hand
    block, bowl = ep.scene.names("block")[0], ep.scene.names("bowl")[0]
    goal = OffsetGoal(block, bowl, "left", "a little")
    ep = replace(ep, template=template.id, goal=goal)
    bx, by = xy_of(ep, bowl)
    assert judge(ep, {block: (bx - 0.10, by)}).success
    assert not judge(ep, {block: (bx - 0.25, by)}).success  # a lot, asked a little
    assert not judge(ep, {block: (bx - 0.01, by)}).success  # dropped in the bowl


def test_corner_distance_to_bowl():
    ep = find_episode(UNSEEN_UNSEEN, "corner_distance_to_bowl")
    assert judge(ep, {ep.goal.block: CORNERS[ep.goal.corner]}).success
    bowl = xy_of(ep, ep.attributes["bowl"])
    closest = min(CORNERS, key=lambda c: np.linalg.norm(np.asarray(CORNERS[c]) - bowl))
    assert closest != ep.goal.corner  # unseen distance is "farthest"
    assert not judge(ep, {ep.goal.block: CORNERS[closest]}).success


def line_moves(blocks, start, step):
    return {b: tuple(np.asarray(start) + i * np.asarray(step)) for i, b in enumerate(blocks)}


def test_line_diagonal():
    ep = find_episode(UNSEEN_UNSEEN, "line", lambda e: len(e.goal.blocks) >= 3)
    assert ep.goal.line == "diagonal"
    blocks = ep.goal.blocks
    assert judge(ep, line_moves(blocks, (-0.1, -0.6), (0.07, 0.07))).success
    assert judge(ep, line_moves(blocks, (-0.1, -0.4), (0.07, -0.07))).success
    assert not judge(ep, line_moves(blocks, (-0.15, -0.5), (0.1, 0.0))).success  # horizontal
    bent = line_moves(blocks, (-0.1, -0.6), (0.07, 0.07))
    x, y = bent[blocks[1]]
    bent[blocks[1]] = (x - 0.03, y + 0.03)
    result = judge(ep, bent)
    assert not result.success and "stray" in result.reason
    cramped = line_moves(blocks, (-0.1, -0.6), (0.03, 0.03))
    assert not judge(ep, cramped).success
    stacked = line_moves(blocks, (-0.1, -0.6), (0.07, 0.07))
    stacked[blocks[0]] = (*stacked[blocks[1]], 0.06)
    assert not judge(ep, stacked).success


def test_line_horizontal_and_vertical():
    ep = find_episode(SEEN_SEEN, "stack_all", lambda e: len(e.goal.blocks) >= 3)
    for line, step, wrong in (("horizontal", (0.08, 0.01), (0.0, 0.08)),
                              ("vertical", (0.01, 0.08), (0.08, 0.0))):
        lined = replace(ep, template="line", goal=LineGoal(ep.goal.blocks, line))
        assert judge(lined, line_moves(ep.goal.blocks, (-0.1, -0.6), step)).success
        assert not judge(lined, line_moves(ep.goal.blocks, (-0.1, -0.6), wrong)).success


def test_disturbed_objects_fail_strict_and_pass_lenient():
    ep = find_episode(SEEN_SEEN, "pick_place", lambda e: e.goal.target.endswith("bowl")
                      and len(e.scene.names("block")) >= 2)
    bystander = next(b for b in ep.scene.names("block") if b != ep.goal.block)
    bx, by = xy_of(ep, bystander)
    result = judge(ep, {ep.goal.block: tuple(xy_of(ep, ep.goal.target)),
                        bystander: (bx + 0.05, by)})
    assert (result.success, result.lenient, result.kind) == (False, True, "collateral")
    assert result.disturbed == (bystander,) and "did not ask" in result.reason
    nudged = judge(ep, {ep.goal.block: tuple(xy_of(ep, ep.goal.target)),
                        bystander: (bx + 0.009, by)})  # under DISTURBED_XY: settling, not a move
    assert (nudged.success, nudged.disturbed, nudged.kind) == (True, (), None)


def test_missing_object_fails_with_reason():
    ep = find_episode(SEEN_SEEN, "stack_all")
    full = state_from(ep.scene)
    partial = SceneState(objects=full.objects[1:])
    result = get_template(ep.template).check(ep, partial)
    assert not result.success and "lacks" in result.reason

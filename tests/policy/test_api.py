"""RobotAPI over the real simulator: CaP's names and conventions, errors and the budget."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from capbench.core.errors import ActionBudgetError, UnknownObjectError, WorkspaceError
from capbench.core.scene import BLOCK_SIZE, COLORS, ObjectSpec, SceneSpec
from capbench.policy.api import RobotAPI
from capbench.sim import TabletopEnv

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", -0.1, -0.4),
    ObjectSpec("blue block", "block", "blue", 0.12, -0.62),
    ObjectSpec("green bowl", "bowl", "green", 0.1, -0.4),
))


@pytest.fixture(scope="module")
def sim() -> Iterator[TabletopEnv]:
    with TabletopEnv(image_size=32) as env:
        yield env


@pytest.fixture
def api(sim: TabletopEnv) -> RobotAPI:
    sim.reset(SCENE)
    return RobotAPI(sim)


def test_namespace_has_caps_names_and_numpy(api: RobotAPI) -> None:
    names = api.namespace()
    for name in ("get_obj_names", "get_obj_pos", "is_obj_visible", "get_bbox", "get_color",
                 "denormalize_xy", "get_corner_positions", "get_side_positions",
                 "get_corner_name", "get_side_name", "put_first_on_second", "get_robot_pos",
                 "goto_pos", "say"):
        assert callable(names[name]), name
    assert names["np"] is np


def test_perception(api: RobotAPI) -> None:
    assert api.get_obj_names() == ["red block", "blue block", "green bowl"]
    pos = api.get_obj_pos("red block")
    assert pos.shape == (2,)
    np.testing.assert_allclose(pos, (-0.1, -0.4), atol=1e-3)
    np.testing.assert_allclose(api.get_obj_pos("the red_block"), pos)
    bbox = api.get_bbox("red block")
    np.testing.assert_allclose(bbox, (-0.12, -0.42, 0.0, -0.08, -0.38, 0.04), atol=1e-3)
    assert api.get_color("green bowl") == COLORS["green"]
    assert api.is_obj_visible("blue block") and not api.is_obj_visible("pink block")
    assert api.get_robot_pos().shape == (3,)


def test_unknown_names_raise_with_the_scene_listed(api: RobotAPI) -> None:
    with pytest.raises(UnknownObjectError, match="red block, blue block, green bowl"):
        api.get_obj_pos("purple block")
    with pytest.raises(UnknownObjectError):
        api.put_first_on_second("red block", "yellow bowl")
    assert api.actions == 0


def test_named_places_follow_caps_conventions(api: RobotAPI) -> None:
    np.testing.assert_allclose(api.denormalize_xy([0.5, 0.5]), (0.0, -0.5))
    np.testing.assert_allclose(api.get_corner_positions(),
                               [(-0.25, -0.25), (0.25, -0.25), (-0.25, -0.75), (0.25, -0.75)])
    np.testing.assert_allclose(api.get_side_positions(),
                               [(0.0, -0.25), (0.25, -0.5), (0.0, -0.75), (-0.25, -0.5)])
    assert api.get_corner_name((-0.2, -0.3)) == "top left corner"
    assert api.get_corner_name(np.array([0.3, -0.8])) == "bottom right corner"
    assert api.get_side_name((-0.24, -0.45)) == "left side"
    assert api.get_side_name((0.01, -0.7)) == "bottom side"


def test_put_first_on_second_block_bowl_and_point(api: RobotAPI) -> None:
    api.put_first_on_second("red block", "blue block")
    x, y, z = api.env.state().pose("red block").position
    assert np.hypot(x - 0.12, y + 0.62) < 0.01 and abs(z - 1.5 * BLOCK_SIZE) < 3e-3
    api.put_first_on_second("red block", "green bowl")
    assert np.linalg.norm(api.get_obj_pos("red block") - (0.1, -0.4)) < 0.01
    api.put_first_on_second("blue block", api.get_corner_positions()[0])
    assert np.linalg.norm(api.get_obj_pos("blue block") - (-0.25, -0.25)) < 0.015
    assert api.actions == 3 and all(r.ok for r in api.action_log)
    assert [e.name for e in api.trace] == ["put_first_on_second"] * 3


def test_blocks_put_at_one_point_stack_there(api: RobotAPI) -> None:
    corner = api.get_corner_positions()[1]
    for name in ("red block", "blue block"):
        api.put_first_on_second(name, corner)
    assert np.linalg.norm(api.get_obj_pos("blue block") - corner) < 3e-3
    assert abs(api.get_bbox("blue block")[2] - BLOCK_SIZE) < 3e-3  # on the red block
    api.put_first_on_second(corner, (0.0, -0.5))  # by point: the top block moves
    assert np.linalg.norm(api.get_obj_pos("blue block") - (0.0, -0.5)) < 3e-3
    assert np.linalg.norm(api.get_obj_pos("red block") - corner) < 3e-3


def test_blocks_put_in_one_bowl_all_end_inside_it(api: RobotAPI) -> None:
    api.put_first_on_second("red block", "green bowl")
    api.put_first_on_second("blue block", "green bowl")  # lands on the red one, inside
    for name in ("red block", "blue block"):
        assert np.linalg.norm(api.get_obj_pos(name) - (0.1, -0.4)) < 0.01, name
    assert api.get_bbox("blue block")[2] > api.get_bbox("red block")[5] - 3e-3


def test_a_failed_grasp_is_logged_not_raised(api: RobotAPI) -> None:
    api.put_first_on_second((0.0, -0.7), "green bowl")
    assert api.actions == 1
    assert not api.action_log[-1].ok
    assert api.action_log[-1].reason == "grasp closed on nothing"


def test_targets_off_the_table_raise_workspace_error(api: RobotAPI) -> None:
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        api.put_first_on_second("red block", (0.5, -0.5))
    with pytest.raises(WorkspaceError):
        api.goto_pos((0.0, -0.9, 0.1))
    with pytest.raises(WorkspaceError, match=r"\(x, y\)"):
        api.put_first_on_second("red block", [0.1])
    assert api.actions == 0


def test_the_21st_action_raises(api: RobotAPI) -> None:
    for i in range(20):
        api.goto_pos((0.1 * (i % 2), -0.5, 0.15))
    assert api.actions == 20 and all(r.ok for r in api.action_log)
    with pytest.raises(ActionBudgetError, match="20 robot actions"):
        api.goto_pos((0.0, -0.5, 0.2))
    assert api.actions == 20
    np.testing.assert_allclose(api.get_robot_pos(), (0.1, -0.5, 0.15), atol=1e-3)


def test_say_is_recorded(api: RobotAPI) -> None:
    api.say("done")
    assert api.said == ["done"]
    assert api.trace[-1].kind == "say"

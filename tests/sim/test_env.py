"""TabletopEnv: building scenes, state round trips, errors, pictures and failed actions."""

from __future__ import annotations

import numpy as np
import pytest

from capbench.core.errors import SceneError, UnknownObjectError, WorkspaceError
from capbench.core.scene import BLOCK_SIZE, SceneState
from capbench.sim import TabletopEnv
from capbench.sim.env import check_workspace


def test_reset_settles_objects_where_the_scene_puts_them(env: TabletopEnv, make_scene) -> None:
    state = env.reset(make_scene(("red", "block", 0.1, -0.4), ("green", "bowl", -0.1, -0.6)))
    assert state.names() == ["red block", "green bowl"]
    np.testing.assert_allclose(state.pose("red block").position, (0.1, -0.4, BLOCK_SIZE / 2),
                               atol=1e-3)
    np.testing.assert_allclose(state.pose("green bowl").position, (-0.1, -0.6, 0.0), atol=1e-9)
    assert env.sim_steps > 0 and env.physics_seconds > 0


@pytest.mark.parametrize(("objects", "message"), [
    ((("red", "block", 0.0, -0.5), ("red", "block", 0.1, -0.4)), "unique"),
    ((("red", "block", 0.0, -0.5), ("blue", "block", 0.01, -0.5)), "overlap"),
    ((("red", "block", 0.0, -0.5), ("blue", "bowl", 0.05, -0.5)), "overlap"),
    ((("red", "block", 0.5, -0.5),), "off the workspace"),
    ((("teal", "block", 0.0, -0.5),), "unknown colour"),
])
def test_bad_scenes_raise_scene_error(env: TabletopEnv, make_scene, objects, message) -> None:
    with pytest.raises(SceneError, match=message):
        env.reset(make_scene(*objects))


def test_set_state_teleports_objects(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene(("red", "block", 0.1, -0.4), ("blue", "block", -0.1, -0.6)))
    moved = SceneState(objects=tuple(
        pose if pose.name == "blue block" else type(pose)(
            name=pose.name, kind=pose.kind, position=(-0.1, -0.6, 0.06),
            orientation=pose.orientation)
        for pose in env.state().objects
    ))
    env.set_state(moved)
    np.testing.assert_allclose(env.state().pose("red block").position, (-0.1, -0.6, 0.06))
    low, high = env.object_aabb("red block")
    np.testing.assert_allclose(low, (-0.12, -0.62, 0.04), atol=1e-4)
    np.testing.assert_allclose(high, (-0.08, -0.58, 0.08), atol=1e-4)


def test_unknown_object_error_lists_the_scene(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene(("red", "block", 0.1, -0.4)))
    with pytest.raises(UnknownObjectError, match="red block"):
        env.object_aabb("purple block")


@pytest.mark.parametrize("point", [(0.35, -0.5, 0.02), (0.0, -0.1, 0.02), (0.0, -0.5, 0.3),
                                   (0.0, -0.5, -0.01), (0.0, -0.5), (np.nan, -0.5, 0.02)])
def test_targets_outside_the_workspace_raise(env: TabletopEnv, make_scene, point) -> None:
    env.reset(make_scene(("red", "block", 0.1, -0.4)))
    steps = env.sim_steps
    with pytest.raises(WorkspaceError, match=r"x|three"):
        env.pick_place((0.1, -0.4, 0.02), point)
    with pytest.raises(WorkspaceError):
        env.move_to(point)
    assert env.sim_steps == steps  # nothing moved


def test_workspace_error_names_the_bounds() -> None:
    with pytest.raises(WorkspaceError, match=r"x must be in \[-0.3, 0.3\]"):
        check_workspace((0.4, -0.5, 0.1))


def test_move_to_is_accurate(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene())
    for target in [(0.2, -0.3, 0.1), (-0.25, -0.75, 0.03), (0.0, -0.5, 0.25)]:
        result = env.move_to(target)
        assert result.ok, result.reason
        assert np.linalg.norm(env.tool_position() - target) < 1e-3


def test_grasping_empty_table_fails_without_raising(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene(("red", "block", 0.1, -0.4)))
    result = env.pick_place((-0.1, -0.6, 0.02), (0.1, -0.6, 0.02))
    assert not result.ok
    assert result.reason == "grasp closed on nothing"
    assert 0 < result.steps < 2000
    np.testing.assert_allclose(env.state().pose("red block").position, (0.1, -0.4, 0.02),
                               atol=1e-3)


def test_a_blocked_descent_ends_within_its_step_cap(env: TabletopEnv, make_scene) -> None:
    # The fingers land on top of the bowl's rim: the arm cannot reach the table there.
    env.reset(make_scene(("green", "bowl", 0.0, -0.5)))
    result = env.pick_place((0.0, -0.5 - 0.067, 0.02), (0.1, -0.3, 0.02))
    assert not result.ok
    assert result.steps < 3000


@pytest.mark.parametrize("camera", ["top", "front"])
def test_render_returns_a_real_picture(env: TabletopEnv, make_scene, camera) -> None:
    env.reset(make_scene(("red", "block", 0.1, -0.4), ("blue", "bowl", -0.1, -0.6)))
    image = env.render(camera)
    assert image.shape == (96, 96, 3) and image.dtype == np.uint8
    assert image.reshape(-1, 3).std(axis=0).max() > 10  # not blank
    reds = (image[..., 0] > 200) & (image[..., 1] < 120) & (image[..., 2] < 120)
    assert reds.sum() > 3  # the red block is in view


def test_top_camera_puts_left_left_and_top_top(env: TabletopEnv, make_scene) -> None:
    env.reset(make_scene(("red", "block", -0.2, -0.3)))
    image = env.render("top")
    rows, cols = np.nonzero((image[..., 0] > 200) & (image[..., 1] < 120))
    assert cols.mean() < image.shape[1] / 2 and rows.mean() < image.shape[0] / 2


def test_recording_grabs_frames_without_changing_the_physics(make_scene) -> None:
    scene = make_scene(("red", "block", 0.1, -0.4))
    finals = []
    for record in (False, True):
        with TabletopEnv(image_size=32) as sim:
            sim.reset(scene)
            if record:
                sim.start_recording(every_n_steps=100)
            sim.pick_place((0.1, -0.4, 0.02), (-0.1, -0.5, 0.02))
            frames = sim.stop_recording() if record else []
            finals.append(sim.state())
    assert finals[0] == finals[1]
    assert len(frames) >= 3 and frames[0].shape == (32, 32, 3)

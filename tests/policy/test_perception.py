"""The robot API under camera perception: model code sees what the detector found, and no
way through the API reaches the simulator's truth.

Each attack is run twice: under ground truth (or in process, without the code process)
it reaches the true place of a block the camera cannot see; under camera perception,
from a code process, it does not.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from capbench.core.errors import CodeProcessFailure, UnknownObjectError
from capbench.core.scene import ObjectPose, ObjectSpec, SceneSpec, SceneState
from capbench.isolation.code_process import CodeProcess, InProcessCode
from capbench.policy.api import RobotAPI
from capbench.policy.perception import CameraView, GroundTruth
from capbench.sim import TabletopEnv

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", 0.1, -0.4),
    ObjectSpec("blue block", "block", "blue", -0.1, -0.4),
    ObjectSpec("green bowl", "bowl", "green", 0.0, -0.6),
))
HIDDEN = "red block"  # under the blue block once `stacked` has run


@pytest.fixture(scope="module")
def env() -> Iterator[TabletopEnv]:
    with TabletopEnv(image_size=32) as sim:
        yield sim


def stacked(env: TabletopEnv) -> tuple[float, float, float]:
    """Reset to SCENE and put the blue block on the red one; the red block's true place."""
    env.reset(SCENE)
    state = env.state()
    red = state.pose(HIDDEN).position
    env.set_state(SceneState(objects=tuple(
        ObjectPose(p.name, p.kind, (red[0], red[1], red[2] + 0.04), p.orientation)
        if p.name == "blue block" else p for p in state.objects)))
    return red


# Model code after the hidden block's place, by every API function that takes a name.
PROBE = f"""
found = {{'names': get_obj_names(), 'visible': is_obj_visible({HIDDEN!r})}}
probes = {{'get_obj_pos': get_obj_pos, 'get_bbox': get_bbox, 'get_color': get_color}}
for probe in probes:
    try:
        found[probe] = str([float(v) for v in probes[probe]({HIDDEN!r})])
    except Exception as exc:
        found[probe] = 'error: ' + str(exc)
say(repr(found))
"""


def probe(env: TabletopEnv, perception: str) -> tuple[dict[str, Any], tuple[float, ...]]:
    red = stacked(env)
    api = RobotAPI(env, perception=perception)  # type: ignore[arg-type]
    runner = CodeProcess(api.namespace(), budget_s=10.0)
    try:
        result = runner.run(PROBE, names=runner.functions)
    finally:
        runner.close()
    assert result.status == "completed", result
    return ast.literal_eval(api.said[-1]), red


def test_ground_truth_gives_the_hidden_block_away(env):
    found, red = probe(env, "ground_truth")
    assert HIDDEN in found["names"] and found["visible"] is True
    np.testing.assert_allclose(ast.literal_eval(found["get_obj_pos"]), red[:2], atol=1e-9)


def test_camera_perception_does_not_give_the_hidden_block_away(env):
    found, _ = probe(env, "camera")
    assert HIDDEN not in found["names"] and found["visible"] is False
    for name in ("get_obj_pos", "get_bbox", "get_color"):
        assert found[name].startswith("error: no object named 'red block'"), found[name]
        # the error lists what the camera sees, not the scene's objects
        assert found[name].endswith("the scene has: blue block, green bowl"), found[name]


def test_acting_on_a_hidden_block_fails_under_camera_and_not_under_ground_truth(env):
    stacked(env)
    with pytest.raises(UnknownObjectError):
        RobotAPI(env, perception="camera").put_first_on_second(HIDDEN, "green bowl")
    stacked(env)
    api = RobotAPI(env)
    api.put_first_on_second(HIDDEN, "green bowl")  # resolved and attempted
    assert api.actions == 1


def test_positions_carry_the_detector_error_not_the_simulator_floats(env):
    env.reset(SCENE)
    truth = {p.name: np.array(p.position[:2]) for p in env.state().objects}
    camera = RobotAPI(env, perception="camera")
    errors = [float(np.linalg.norm(camera.get_obj_pos(n) - truth[n])) for n in truth]
    assert all(0 < e < 0.004 for e in errors), errors
    ground = RobotAPI(env)
    assert all(np.array_equal(ground.get_obj_pos(n), truth[n]) for n in truth)


REACH = """
api = get_obj_pos.__self__
say(repr([float(v) for v in api.env.state().pose('red block').position]))
"""


def test_the_simulator_behind_the_api_is_out_of_reach_of_a_code_process(env):
    """In process, a bound method leads to the env and its truth; from a code process
    (even with the AST check off) it leads nowhere."""
    red = stacked(env)
    api = RobotAPI(env, perception="camera")
    bare = InProcessCode(api.namespace(), budget_s=5.0)
    assert bare.run(REACH, names=bare.functions).status == "completed"
    np.testing.assert_allclose(ast.literal_eval(api.said[-1]), red)
    api = RobotAPI(env, perception="camera")
    runner = CodeProcess(api.namespace(), budget_s=5.0, checks=False)
    try:
        result = runner.run(REACH, names=runner.functions)
    except CodeProcessFailure as exc:
        result = exc  # type: ignore[assignment]
    finally:
        runner.close()
    assert api.said == []
    assert getattr(result, "status", None) == "code_error", result


def test_the_camera_looks_once_per_scene_state(env):
    env.reset(SCENE)
    api = RobotAPI(env, perception="camera")
    for _ in range(3):
        api.get_obj_names()
        api.get_obj_pos("red block")
    report = api.objects.report()
    assert report is not None and report.frames == 1 and report.cpu_s > 0
    api.put_first_on_second("red block", "green bowl")
    api.get_obj_pos("red block")
    report = api.objects.report()
    assert report is not None and report.frames == 2
    assert report.first_view["block"].objects == 2 and report.first_view["block"].missed == 0
    assert report.every_view["block"].objects == 4  # both views, summed
    assert len(report.every_view["block"].errors_mm) == 4 - report.every_view["block"].missed


def test_a_hidden_block_counts_as_missed_in_every_view_not_the_first(env):
    env.reset(SCENE)
    api = RobotAPI(env, perception="camera")
    api.get_obj_names()
    stacked(env)  # the same scene, the blue block now on the red one
    api.get_obj_names()
    report = api.objects.report()
    assert report is not None and report.frames == 2
    assert report.first_view["block"].missed == 0
    assert report.every_view["block"].missed == 1


def test_ground_truth_names_need_no_reset_and_camera_names_wait_for_one(env):
    settled: list[bool] = []
    ground = RobotAPI(env, scene=SCENE, settled=lambda: settled.append(True))
    assert ground.get_obj_names() == SCENE.names() and settled == []
    env.reset(SCENE)
    camera = RobotAPI(env, scene=SCENE, settled=lambda: settled.append(True),
                      perception="camera")
    assert sorted(camera.get_obj_names()) == sorted(SCENE.names()) and settled
    assert isinstance(ground.objects, GroundTruth) and isinstance(camera.objects, CameraView)
    assert ground.objects.report() is None

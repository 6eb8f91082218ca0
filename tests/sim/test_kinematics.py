"""The authored URDF agrees with the DH kinematics, and our IK is exact where it must work."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from capbench.core.scene import NORMALIZED_X, NORMALIZED_Y, WORKSPACE_X, WORKSPACE_Y
from capbench.sim import kinematics as kin
from capbench.sim.env import TOOL_Z
from capbench.sim.robot import ARM_JOINTS, ASSETS


def test_home_pose_points_the_tool_down() -> None:
    pose = kin.flange_pose(kin.HOME_Q)
    np.testing.assert_allclose(pose[:3, :3], kin.TOOL_DOWN, atol=1e-9)
    assert 0.3 < kin.tcp_position(kin.HOME_Q)[2] < 0.4


def test_urdf_link_frames_match_dh_forward_kinematics() -> None:
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(ASSETS / "ur5e_gripper.urdf"), useFixedBase=True,
                           physicsClientId=client)
        names = {pb.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                 for j in range(pb.getNumJoints(body, physicsClientId=client))}
        rng = np.random.default_rng(3)
        for _ in range(5):
            q = rng.uniform(-np.pi, np.pi, size=6)
            for name, value in zip(ARM_JOINTS, q, strict=True):
                pb.resetJointState(body, names[name], value, physicsClientId=client)
            link = pb.getLinkState(body, names["tcp_joint"], computeForwardKinematics=True,
                                   physicsClientId=client)
            np.testing.assert_allclose(link[4], kin.tcp_position(q), atol=1e-6)
            rotation = np.array(pb.getMatrixFromQuaternion(link[5])).reshape(3, 3)
            np.testing.assert_allclose(rotation, kin.flange_pose(q)[:3, :3], atol=1e-6)
    finally:
        pb.disconnect(client)


@pytest.mark.parametrize("x", [WORKSPACE_X[0], 0.0, WORKSPACE_X[1]])
@pytest.mark.parametrize("y", [WORKSPACE_Y[0], -0.5, WORKSPACE_Y[1]])
@pytest.mark.parametrize("z", [0.02, 0.2, TOOL_Z[1]])
def test_ik_reaches_the_whole_workspace_top_down(x: float, y: float, z: float) -> None:
    solution = kin.solve_ik(np.array([x, y, z]))
    assert solution.position_error < 1e-4
    assert solution.orientation_error < 1e-3
    np.testing.assert_allclose(kin.tcp_position(solution.q), [x, y, z], atol=1e-4)
    assert np.all(np.abs(solution.q) <= kin.JOINT_LIMITS)


def test_ik_reports_an_unreachable_point() -> None:
    assert not kin.solve_ik(np.array([0.0, -1.5, 0.1])).ok()


def test_named_square_lies_inside_the_workspace() -> None:
    assert WORKSPACE_X[0] < NORMALIZED_X[0] and NORMALIZED_X[1] < WORKSPACE_X[1]
    assert WORKSPACE_Y[0] < NORMALIZED_Y[0] and NORMALIZED_Y[1] < WORKSPACE_Y[1]


def test_ik_stays_on_the_home_branch_everywhere() -> None:
    # A flipped shoulder or elbow between two targets would sweep the arm through the table.
    grid = [(x, y, z) for x in np.linspace(*WORKSPACE_X, 7) for y in np.linspace(*WORKSPACE_Y, 7)
            for z in (0.0, 0.1, TOOL_Z[1])]
    solutions = np.array([kin.solve_ik(np.array(p)).q for p in grid])
    np.testing.assert_allclose(kin.solve_ik(kin.tcp_position(kin.HOME_Q)).q, kin.HOME_Q,
                               atol=1e-9)
    assert np.all((solutions[:, 0] > 0) & (solutions[:, 0] < np.pi))  # base faces the table
    assert np.all((solutions[:, 1] > -np.pi) & (solutions[:, 1] < 0))  # shoulder up
    assert np.all(solutions[:, 2] > 0)  # elbow up
    np.testing.assert_allclose(solutions[:, 4], kin.HOME_Q[4])  # wrist down

"""UR5e forward and inverse kinematics from Universal Robots' published DH parameters.

Our own IK (not PyBullet's) so that a solve is exact to a fraction of a millimetre,
cheap (analytic Jacobian, a handful of damped least-squares steps) and independent of
the simulator's state. `assets/ur5e_gripper.urdf` is built from the same table; a test
checks that PyBullet's link frames agree with `flange_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Standard DH (theta offsets 0), DESIGN.md §10.
DH_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
DH_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
JOINT_LIMITS = np.array([2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
JOINT_EFFORT = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])  # N·m
JOINT_MAX_VELOCITY = np.pi  # rad/s (180°/s)

# CaP's home pose; the tool points straight down.
HOME_Q = np.array([np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, 3 * np.pi / 2, 0.0])
# Flange to the tool centre point (the middle of the finger pads), along the flange z axis.
TCP_OFFSET = 0.15
# Top-down tool orientation: tool z down, tool x along world -x (fingers close along x).
TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])

_Y, _Z = [1, 2, 0], [2, 0, 1]  # index shifts for a row-wise cross product
_COS_ALPHA = np.cos(DH_ALPHA)
_SIN_ALPHA = np.sin(DH_ALPHA)


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray
    position_error: float  # metres, TCP
    orientation_error: float  # radians

    def ok(self, tolerance: float = 2e-3) -> bool:
        return self.position_error <= tolerance and self.orientation_error <= 1e-2


def _frames(q: np.ndarray) -> list[np.ndarray]:
    """DH frames 0..6 as 4x4 matrices in the base frame."""
    frames = [np.eye(4)]
    t = np.eye(4)
    for i in range(6):
        c, s = np.cos(q[i]), np.sin(q[i])
        ca, sa = _COS_ALPHA[i], _SIN_ALPHA[i]
        step = np.array([
            [c, -s * ca, s * sa, DH_A[i] * c],
            [s, c * ca, -c * sa, DH_A[i] * s],
            [0.0, sa, ca, DH_D[i]],
            [0.0, 0.0, 0.0, 1.0],
        ])
        t = t @ step
        frames.append(t)
    return frames


def flange_pose(q: np.ndarray) -> np.ndarray:
    """The flange (DH frame 6) as a 4x4 matrix."""
    return _frames(np.asarray(q, dtype=float))[-1]


def tcp_position(q: np.ndarray) -> np.ndarray:
    pose = flange_pose(q)
    return pose[:3, 3] + TCP_OFFSET * pose[:3, 2]


def _rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    r = target @ current.T
    return 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def solve_ik(
    target: np.ndarray,
    seed: np.ndarray = HOME_Q,
    *,
    max_iterations: int = 100,
    damping: float = 1e-4,
) -> IKSolution:
    """Joint angles putting the TCP at `target` with the tool pointing down.

    Damped least squares with the geometric Jacobian; stops when the residual is below
    0.01 mm and 0.1 mrad, or after `max_iterations` (the caller checks `ok()`).
    """
    target = np.asarray(target, dtype=float)
    q = np.array(seed, dtype=float)
    pos_err = np.zeros(3)
    rot_err = np.zeros(3)
    for _ in range(max_iterations):
        frames = _frames(q)
        end = frames[-1]
        tcp = end[:3, 3] + TCP_OFFSET * end[:3, 2]
        pos_err = target - tcp
        rot_err = _rotation_error(TOOL_DOWN, end[:3, :3])
        if np.linalg.norm(pos_err) < 1e-5 and np.linalg.norm(rot_err) < 1e-4:
            break
        axes = np.array([f[:3, 2] for f in frames[:6]])
        arms = tcp - np.array([f[:3, 3] for f in frames[:6]])
        jac = np.empty((6, 6))
        # Linear rows: axis x (tcp - joint origin), written out (np.cross is slow here).
        jac[:3] = (axes[:, _Y] * arms[:, _Z] - axes[:, _Z] * arms[:, _Y]).T
        jac[3:] = axes.T
        err = np.concatenate([pos_err, rot_err])
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
        q = np.clip(q, -JOINT_LIMITS, JOINT_LIMITS)
    return IKSolution(q=q, position_error=float(np.linalg.norm(pos_err)),
                      orientation_error=float(np.linalg.norm(rot_err)))

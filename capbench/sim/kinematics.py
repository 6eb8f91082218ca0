"""UR5e forward and inverse kinematics from Universal Robots' published DH parameters.

Our own closed-form IK (not PyBullet's iterative one) so that a solve is exact, cheap,
always on the same arm branch and independent of the simulator's state.
`assets/ur5e_gripper.urdf` is built from the same table; a test checks that PyBullet's
link frames agree with `flange_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Standard DH (theta offsets 0), from Universal Robots' published table (docs/sim.md).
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


def _near_home(q: np.ndarray) -> np.ndarray:
    """Each angle's 2-pi equivalent closest to the home pose (no needless full turns)."""
    return HOME_Q + (q - HOME_Q + np.pi) % (2 * np.pi) - np.pi


def solve_ik(target: np.ndarray) -> IKSolution:
    """Joint angles putting the TCP at `target` with the tool pointing down.

    Closed form for the top-down tool, always on the branch of CaP's home pose
    (shoulder left of the arm plane, elbow up, wrist down), so consecutive targets
    never flip the arm and straight joint-space moves stay above the table. The
    residual is checked with forward kinematics; the caller checks `ok()`.
    """
    x, y, z = np.asarray(target, dtype=float)
    a2, a3 = DH_A[1], DH_A[2]
    d1, d4, d5 = DH_D[0], DH_D[3], DH_D[4]
    p5 = np.array([x, y, z + TCP_OFFSET + DH_D[5]])  # wrist-2 centre, above the flange
    radius = float(np.hypot(p5[0], p5[1]))
    if radius <= d4:
        return IKSolution(q=HOME_Q.copy(), position_error=float("inf"),
                          orientation_error=float("inf"))
    q1 = np.arctan2(p5[1], p5[0]) + np.arccos(d4 / radius) + np.pi / 2
    normal = np.array([np.sin(q1), -np.cos(q1), 0.0])  # joints 2-4 axis
    along = np.array([np.cos(q1), np.sin(q1), 0.0])  # frame 1's x axis
    p3 = p5 + d5 * along - d4 * normal  # the elbow-to-wrist chain ends here
    vx, vy = float((p3 - [0.0, 0.0, d1]) @ along), float(p3[2] - d1)
    c3 = (vx * vx + vy * vy - a2 * a2 - a3 * a3) / (2 * a2 * a3)
    q3 = np.arccos(np.clip(c3, -1.0, 1.0))
    q2 = np.arctan2(vy, vx) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
    q = np.array([q1, q2, q3, -np.pi / 2 - q2 - q3, -np.pi / 2, 0.0])
    wrist = _frames(q)[5][:3, :3]  # frame 5 does not depend on q6
    turn = wrist.T @ TOOL_DOWN
    q[5] = np.arctan2(turn[1, 0], turn[0, 0])
    q = np.clip(_near_home(q), -JOINT_LIMITS, JOINT_LIMITS)
    pose = flange_pose(q)
    tcp = pose[:3, 3] + TCP_OFFSET * pose[:3, 2]
    return IKSolution(q=q, position_error=float(np.linalg.norm(np.asarray(target) - tcp)),
                      orientation_error=float(np.linalg.norm(_rotation_error(TOOL_DOWN,
                                                                             pose[:3, :3]))))

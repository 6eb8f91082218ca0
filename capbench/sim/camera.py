"""The two cameras and CPU rendering with PyBullet's TinyRenderer (no GL, no display).

"top" looks straight down at the workspace with image-up = +y (toward the robot), so
image-left is the scene's left. Its near plane sits just above a four-block tower, so the
arm hovering above the table is clipped away and the picture shows what a checker sees.
"front" looks from the far edge of the table toward the robot and shows everything.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pybullet as pb

from capbench.sim.png import encode_png

Camera = Literal["top", "front"]
CAMERAS: tuple[Camera, ...] = ("top", "front")


@dataclass(frozen=True)
class CameraSpec:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_deg: float
    near: float
    far: float


_SPECS: dict[Camera, CameraSpec] = {
    # 1 m above the table centre; the near plane is 0.172 m above the table.
    "top": CameraSpec(eye=(0.0, -0.5, 1.0), target=(0.0, -0.5, 0.0), up=(0.0, 1.0, 0.0),
                      fov_deg=38.0, near=0.828, far=1.2),
    # Far enough back that the near corners (y = -0.75) are in view, with the arm behind.
    "front": CameraSpec(eye=(0.0, -1.3, 0.62), target=(0.0, -0.42, 0.05), up=(0.0, 0.0, 1.0),
                        fov_deg=50.0, near=0.05, far=3.0),
}


def render(client: int, camera: Camera, size: int) -> np.ndarray:
    """An RGB image (size x size x 3, uint8) from `camera`."""
    if camera not in _SPECS:
        raise ValueError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    spec = _SPECS[camera]
    view = pb.computeViewMatrix(spec.eye, spec.target, spec.up, physicsClientId=client)
    projection = pb.computeProjectionMatrixFOV(spec.fov_deg, 1.0, spec.near, spec.far,
                                               physicsClientId=client)
    _, _, rgba, _, _ = pb.getCameraImage(
        size, size, view, projection, renderer=pb.ER_TINY_RENDERER,
        lightDirection=(0.4, -0.6, 1.0), shadow=0, physicsClientId=client,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()


def project(camera: Camera, size: int, points: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of each world point (N x 3) in a `size` x `size` image of `camera`.

    The same look-at and perspective as `render`, done in numpy, so pictures can label
    what they show without a PyBullet client.
    """
    spec = _SPECS[camera]
    eye, target, up = (np.asarray(v, dtype=float) for v in (spec.eye, spec.target, spec.up))
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    relative = np.atleast_2d(np.asarray(points, dtype=float)) - eye
    x_cam, y_cam, depth = relative @ right, relative @ true_up, relative @ forward
    scale = 1.0 / np.tan(np.radians(spec.fov_deg) / 2)
    ndc_x, ndc_y = scale * x_cam / depth, scale * y_cam / depth
    return np.stack([(ndc_x + 1) / 2 * size, (1 - ndc_y) / 2 * size], axis=1)


def top_view_png(client: int, size: int) -> bytes:
    """The top camera's picture as PNG bytes (what `observation: image` shows a model)."""
    return encode_png(render(client, "top", size))

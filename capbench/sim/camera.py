"""The two cameras and CPU rendering with PyBullet's TinyRenderer (no GL, no display).

"top" looks straight down at the workspace with image-up = +y (toward the robot), so
image-left is the scene's left. Its near plane sits just above a four-block tower, so the
arm hovering above the table is clipped away and the picture shows what a checker sees.
"front" looks from the far edge of the table toward the robot and shows everything.

`render_rgbd` adds the depth buffer in metres and `back_project` turns it into world points
with the camera's intrinsics (field of view, image size) and pose: what the camera
perception of docs/perception.md reads. `top_view_png` is the top view as PNG bytes, the
picture a model may be shown.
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
    return _capture(client, camera, size)[0]


def render_rgbd(client: int, camera: Camera, size: int) -> tuple[np.ndarray, np.ndarray]:
    """An RGB image (size x size x 3, uint8) and each pixel's depth along the view axis in
    metres (size x size), from one render."""
    rgb, buffer = _capture(client, camera, size)
    spec = _SPECS[camera]
    # OpenGL's depth buffer is non-linear in [0, 1]; this inverts its perspective division.
    depth = spec.far * spec.near / (spec.far - (spec.far - spec.near) * buffer)
    return rgb, depth


def top_view_png(client: int, size: int) -> bytes:
    """The top view as PNG bytes (what `observation: image` shows a model), encoded by
    `capbench.sim.png`: the same pixels give the same bytes, which cassettes key on."""
    return encode_png(render(client, "top", size))


def _capture(client: int, camera: Camera, size: int) -> tuple[np.ndarray, np.ndarray]:
    if camera not in _SPECS:
        raise ValueError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    spec = _SPECS[camera]
    view = pb.computeViewMatrix(spec.eye, spec.target, spec.up, physicsClientId=client)
    projection = pb.computeProjectionMatrixFOV(spec.fov_deg, 1.0, spec.near, spec.far,
                                               physicsClientId=client)
    _, _, rgba, depth, _ = pb.getCameraImage(
        size, size, view, projection, renderer=pb.ER_TINY_RENDERER,
        lightDirection=(0.4, -0.6, 1.0), shadow=0, flags=pb.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()
    return rgb, np.asarray(depth, dtype=float).reshape(size, size)


@dataclass(frozen=True)
class _Frame:
    """A camera's pose as orthonormal axes, and its focal scale (1 / tan(fov / 2))."""

    eye: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    scale: float


def _frame(camera: Camera) -> _Frame:
    spec = _SPECS[camera]
    eye, target, up = (np.asarray(v, dtype=float) for v in (spec.eye, spec.target, spec.up))
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return _Frame(eye=eye, right=right, up=np.cross(right, forward), forward=forward,
                  scale=1.0 / np.tan(np.radians(spec.fov_deg) / 2))


def project(camera: Camera, size: int, points: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of each world point (N x 3) in a `size` x `size` image of `camera`.

    The same look-at and perspective as `render`, done in numpy, so pictures can label
    what they show without a PyBullet client.
    """
    frame = _frame(camera)
    relative = np.atleast_2d(np.asarray(points, dtype=float)) - frame.eye
    x_cam, y_cam, depth = relative @ frame.right, relative @ frame.up, relative @ frame.forward
    ndc_x, ndc_y = frame.scale * x_cam / depth, frame.scale * y_cam / depth
    return np.stack([(ndc_x + 1) / 2 * size, (1 - ndc_y) / 2 * size], axis=1)


def back_project(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """The world point (x, y, z) seen at each pixel's centre, from its depth in metres
    (`render_rgbd`): H x W x 3, the inverse of `project`."""
    frame = _frame(camera)
    size = depth.shape[0]
    # TinyRenderer samples column c at x_ndc = 2c/size - 1 and row r at
    # y_ndc = 1 - 2(r + 1)/size (it draws bottom-up, then flips): measured against the
    # simulator, other pixel centres put every point half a pixel off.
    steps = np.arange(size) * 2 / size
    ndc_x = steps - 1
    ndc_y = 1 - steps - 2 / size
    x_cam = ndc_x[None, :] * depth / frame.scale
    y_cam = ndc_y[:, None] * depth / frame.scale
    return (frame.eye + x_cam[..., None] * frame.right + y_cam[..., None] * frame.up
            + depth[..., None] * frame.forward)

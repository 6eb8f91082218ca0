"""Camera perception: blocks and bowls found in the top view's RGB-D image, not read from
the simulator.

The detector sees only pixels: each pixel's colour and its depth, back-projected to a
world point with the top camera's intrinsics and pose (`camera.back_project`). It knows
the scene's vocabulary (the palette of `scene.COLORS`, the two kinds and their sizes), never
the scene's object list. Per colour:

- a **block** is a flat top face: pixels of that colour more than 2.5 cm above the table
  whose depth changes by under 2 mm to each neighbour, eroded by two pixels so that the
  6 mm rim of a bowl (flat too, 4.5 cm high) does not survive and a 4 cm face does;
- a **bowl** is what is left of that colour once the block and its sides are taken out,
  if it spans most of a bowl's 14 cm;

and the name is "<colour> <kind>", as the scene's vocabulary names objects. What is
hidden (a block under another) or too small (a block seen edge-on) is missing; positions
carry the error of pixels and shading. `score` measures that error against the
simulator's state, which only the trusted side (the manifest, the records) may see:
docs/perception.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capbench.core.scene import BLOCK_SIZE, BOWL_DIAMETER, COLORS, ObjectKind, SceneState
from capbench.results.record import KindScore
from capbench.sim.camera import back_project, render_rgbd

PERCEPTION_SIZE = 240  # pixels a side: 2.9 mm per pixel on the table
TABLE_CLEARANCE = 0.003  # m above the table before a pixel is an object's
BLOCK_TOP_MIN = 0.025  # m: a block's top face is higher (a bowl's floor is at 6 mm)
FLAT_STEP = 0.002  # m of depth change to a neighbour within one flat face
ERODE = 2  # pixels taken off a flat region's edge
MIN_BLOCK_CORE = 30  # pixels of eroded top face (a block resting on the table leaves 64-81)
MIN_BOWL_PIXELS = 400  # an empty bowl covers 2,100-2,200 pixels
MIN_BOWL_SPAN = 0.6 * BOWL_DIAMETER
BLOCK_CLEAR = 0.75 * BLOCK_SIZE  # m around a block's centre that belong to the block
# Colour match: a pixel is the palette colour c that best explains it as k * c (shading
# scales a colour), if the rest is under this share of its brightness.
MAX_COLOR_RESIDUAL = 0.12
SHADE_RANGE = (0.45, 1.25)
# A detection farther than this from the object of its name has not found that object.
MATCH_RADIUS = 0.05


@dataclass(frozen=True)
class Detection:
    """One object the camera found: its name, where (a block's centre, a bowl's base) and
    its axis-aligned bounds, in metres."""

    name: str
    kind: ObjectKind
    color: str
    position: tuple[float, float, float]
    low: tuple[float, float, float]
    high: tuple[float, float, float]


def look(client: int) -> tuple[Detection, ...]:
    """Render the top view of PyBullet client `client` and detect what it shows."""
    rgb, depth = render_rgbd(client, "top", PERCEPTION_SIZE)
    return detect(rgb, back_project("top", depth))


def detect(rgb: np.ndarray, points: np.ndarray) -> tuple[Detection, ...]:
    """Blocks and bowls in an RGB image (H x W x 3) whose pixels see world `points`
    (H x W x 3): blocks first, each kind in the palette's order."""
    height = points[..., 2]
    labels = _color_labels(rgb, height > TABLE_CLEARANCE)
    flat = _flat(height)
    blocks: list[Detection] = []
    bowls: list[Detection] = []
    for index, color in enumerate(COLORS):
        rows, cols = np.nonzero(labels == index)
        if not len(rows):
            continue
        # the colour's bounding box: all it holds, at a fraction of the image's cost
        box = np.s_[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
        mask, seen = labels[box] == index, points[box]
        block = _block(color, mask & flat[box] & (height[box] > BLOCK_TOP_MIN), mask, seen)
        if block is not None:
            blocks.append(block)
            near = np.hypot(seen[..., 0] - block.position[0],
                            seen[..., 1] - block.position[1]) < BLOCK_CLEAR
            mask &= ~near
        bowl = _bowl(color, mask, seen)
        if bowl is not None:
            bowls.append(bowl)
    return (*blocks, *bowls)


def score(detections: tuple[Detection, ...], state: SceneState) -> dict[str, KindScore]:
    """The detector against the truth, per kind: objects, misses, false detections and
    the xy error (mm) of each object found within `MATCH_RADIUS` of where it is."""
    found = {d.name: d for d in detections}
    scores: dict[str, KindScore] = {}
    for kind in ("block", "bowl"):
        truth = {p.name: p for p in state.objects if p.kind == kind}
        errors: list[float] = []
        for name, pose in truth.items():
            seen = found.get(name)
            if seen is None:
                continue
            error = float(np.hypot(seen.position[0] - pose.position[0],
                                   seen.position[1] - pose.position[1]))
            if error <= MATCH_RADIUS:
                errors.append(round(error * 1000, 2))
        claimed = sum(1 for d in detections if d.kind == kind)
        scores[kind] = KindScore(objects=len(truth), missed=len(truth) - len(errors),
                                 false_detections=claimed - len(errors), errors_mm=errors)
    return scores


def _color_labels(rgb: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Each pixel's palette index (in `COLORS` order), or -1 when no colour explains it
    or it is not a candidate."""
    pixels = rgb[candidates].astype(float)
    palette = np.array(list(COLORS.values()), dtype=float)
    norms = (palette**2).sum(axis=1)
    dots = pixels @ palette.T
    shade = dots / norms  # the best k per pixel and colour
    squared = np.maximum((pixels**2).sum(axis=1)[:, None] - dots * shade, 0.0)
    squared[(shade < SHADE_RANGE[0]) | (shade > SHADE_RANGE[1])] = np.inf
    best = squared.argmin(axis=1)
    brightness = (pixels**2).sum(axis=1) + 1e-9
    good = squared[np.arange(len(best)), best] < MAX_COLOR_RESIDUAL**2 * brightness
    labels = np.full(rgb.shape[:2], -1)
    labels[candidates] = np.where(good, best, -1)
    return labels


def _flat(height: np.ndarray) -> np.ndarray:
    """Pixels whose four neighbours lie within `FLAT_STEP` of their height."""
    padded = np.pad(height, 1, mode="edge")
    core = padded[1:-1, 1:-1]
    steps = [padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]]
    return np.logical_and.reduce([np.abs(core - s) < FLAT_STEP for s in steps])


def _erode(mask: np.ndarray, times: int) -> np.ndarray:
    for _ in range(times):
        padded = np.pad(mask, 1, constant_values=False)
        mask = (padded[1:-1, 1:-1] & padded[:-2, 1:-1] & padded[2:, 1:-1]
                & padded[1:-1, :-2] & padded[1:-1, 2:])
    return mask


def _around_median(mask: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """The pixels of `mask` within `radius` (xy) of their median point: the object, without
    stray pixels of its colour elsewhere (there is one object per colour and kind)."""
    centre = np.median(points[mask][:, :2], axis=0)
    near = np.hypot(points[..., 0] - centre[0], points[..., 1] - centre[1]) < radius
    return mask & near


def _block(color: str, top: np.ndarray, mask: np.ndarray, points: np.ndarray
           ) -> Detection | None:
    """The block of `color`: its eroded top face `top` (one block per colour, so stray
    flat pixels far from the face's median are left out), if enough of it is seen."""
    core = _erode(top, ERODE)
    if core.sum() < MIN_BLOCK_CORE:
        return None
    core = _around_median(core, points, BLOCK_CLEAR)
    centre = points[core].mean(axis=0)
    top_z = float(np.median(points[core][:, 2]))
    # the whole face: this colour, at the core's height, within the block's half-diagonal
    near = np.hypot(points[..., 0] - centre[0], points[..., 1] - centre[1]) < BLOCK_CLEAR
    face = points[mask & near & (np.abs(points[..., 2] - top_z) < FLAT_STEP * 2)]
    x, y = face[:, 0].mean(), face[:, 1].mean()
    low, high = face[:, :2].min(axis=0), face[:, :2].max(axis=0)
    return Detection(
        name=f"{color} block", kind="block", color=color,
        position=(float(x), float(y), top_z - BLOCK_SIZE / 2),
        low=(float(low[0]), float(low[1]), top_z - BLOCK_SIZE),
        high=(float(high[0]), float(high[1]), top_z),
    )


def _bowl(color: str, mask: np.ndarray, points: np.ndarray) -> Detection | None:
    """The bowl of `color`: the rest of that colour, if it spans most of a bowl."""
    if mask.sum() < MIN_BOWL_PIXELS:
        return None
    region = _around_median(mask, points, BOWL_DIAMETER / 2 + 0.01)
    seen = points[region]
    low, high = seen.min(axis=0), seen.max(axis=0)
    if min(high[0] - low[0], high[1] - low[1]) < MIN_BOWL_SPAN:
        return None
    x, y = (low[:2] + high[:2]) / 2
    base = 0.0  # bowls stand on the table: their base is the table's plane
    return Detection(
        name=f"{color} bowl", kind="bowl", color=color,
        position=(float(x), float(y), base),
        low=(float(low[0]), float(low[1]), base), high=(float(high[0]), float(high[1]),
                                                        float(high[2])),
    )

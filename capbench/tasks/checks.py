"""Spatial predicates checkers share, each returning (ok, reason) so failures explain themselves.

Reasons name objects and measured distances, so a failed episode can be understood from
its record alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from capbench.core.scene import BLOCK_SIZE, SceneState
from capbench.tasks import tolerances as tol

Verdict = tuple[bool, str]


def xy(final: SceneState, name: str) -> np.ndarray:
    return np.array(final.pose(name).position[:2])


def z(final: SceneState, name: str) -> float:
    return float(final.pose(name).position[2])


def nearest(point: np.ndarray, named: Mapping[str, Sequence[float] | np.ndarray]) -> str:
    """The name whose point is closest to `point` in xy."""
    return min(named, key=lambda name: float(np.linalg.norm(point - np.asarray(named[name]))))


def on_block(final: SceneState, top: str, bottom: str) -> Verdict:
    """`top` rests on `bottom`: centred within ON_BLOCK_XY, one block height above it."""
    gap = float(np.linalg.norm(xy(final, top) - xy(final, bottom)))
    rise = z(final, top) - z(final, bottom)
    if gap >= tol.ON_BLOCK_XY:
        return False, f"{top} is {gap:.3f} m off {bottom} in xy (needs < {tol.ON_BLOCK_XY})"
    if abs(rise - BLOCK_SIZE) > tol.ON_BLOCK_Z:
        needs = f"needs {BLOCK_SIZE} +- {tol.ON_BLOCK_Z}"
        return False, f"{top} is {rise:.3f} m above {bottom} ({needs})"
    return True, f"{top} on {bottom}"


def in_bowl(final: SceneState, block: str, bowl: str) -> Verdict:
    """`block` lies within IN_BOWL_XY of `bowl`'s centre."""
    gap = float(np.linalg.norm(xy(final, block) - xy(final, bowl)))
    if gap >= tol.IN_BOWL_XY:
        return False, f"{block} is {gap:.3f} m from {bowl}'s centre (needs < {tol.IN_BOWL_XY})"
    return True, f"{block} in {bowl}"


def at_place(final: SceneState, block: str, place: str, point: Sequence[float]) -> Verdict:
    """`block` lies within AT_PLACE_XY of the named place's point."""
    gap = float(np.linalg.norm(xy(final, block) - np.asarray(point)))
    if gap >= tol.AT_PLACE_XY:
        return False, f"{block} is {gap:.3f} m from the {place} (needs < {tol.AT_PLACE_XY})"
    return True, f"{block} at the {place}"


def on_table(final: SceneState, block: str) -> Verdict:
    """`block` rests directly on the table (not on another block or fallen through)."""
    height = z(final, block)
    if abs(height - tol.BLOCK_REST_Z) > tol.ON_TABLE_Z:
        return False, f"{block} is at z = {height:.3f} m, not resting on the table"
    return True, f"{block} on the table"


def tower(final: SceneState, blocks: Sequence[str]) -> Verdict:
    """All `blocks` form one tower standing on the table (judged from the lowest up)."""
    ordered = sorted(blocks, key=lambda name: z(final, name))
    ok, reason = on_table(final, ordered[0])
    if not ok:
        return False, f"no tower: {reason}"
    for lower, upper in zip(ordered[:-1], ordered[1:], strict=True):
        ok, reason = on_block(final, upper, lower)
        if not ok:
            return False, f"no tower: {reason}"
    return True, "tower of " + ", ".join(ordered) + " (bottom first)"


def stacked(final: SceneState, blocks: Sequence[str]) -> tuple[bool, ...]:
    """For each block but the lowest: whether it rests on one of the others (tower sub-goals)."""
    ordered = sorted(blocks, key=lambda name: z(final, name))
    return tuple(
        any(on_block(final, upper, lower)[0] for lower in ordered if lower != upper)
        for upper in ordered[1:]
    )


def every(verdicts: Iterable[Verdict]) -> Verdict:
    """All verdicts hold; the reason is the first failure, else the successes joined."""
    reasons = []
    for ok, reason in verdicts:
        if not ok:
            return False, reason
        reasons.append(reason)
    return True, "; ".join(reasons)

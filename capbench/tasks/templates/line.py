"""`line`: "Put all the blocks in a {line} line" (horizontal, vertical or diagonal).

Judged on shape only: at least `LINE_MIN_BLOCKS` blocks on the table, pairwise
`LINE_MIN_SPACING` apart, within `LINE_MAX_RESIDUAL` of their fitted line, at the named
angle. The sampler keeps at least one of the oracle's candidate lines clear of every
object, so the task never needs clearing the table first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capbench.core.scene import MIDDLE, SceneSpec, SceneState
from capbench.tasks import checks
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Sample, TemplateBase
from capbench.tasks.scenes import Layout, choose, is_clear, pick_layout_colors
from capbench.tasks.snippets import BLOCK_NAMES, lines
from capbench.tasks.vocab import Vocabulary

_D = round(float(np.sqrt(0.5)), 4)
# Unit directions a line of each kind may run along.
LINE_DIRECTIONS: dict[str, tuple[tuple[float, float], ...]] = {
    "horizontal": ((1.0, 0.0),),
    "vertical": ((0.0, 1.0),),
    "diagonal": ((_D, _D), (_D, -_D)),
}
# The oracle's candidates: lines through the middle shifted sideways by these offsets,
# blocks `SLOT_SPACING` apart along them.
OFFSETS = tuple(round(float(v), 2) for v in np.linspace(-0.2, 0.2, 9))
SLOT_SPACING = 0.1


@dataclass(frozen=True)
class LineGoal:
    blocks: tuple[str, ...]
    line: str


def candidate_slots(line: str, n_blocks: int) -> list[np.ndarray]:
    """The (n_blocks, 2) slot arrays of every candidate line, as the oracle program builds them."""
    candidates = []
    for dx, dy in LINE_DIRECTIONS[line]:
        direction, normal = np.array([dx, dy]), np.array([-dy, dx])
        for offset in OFFSETS:
            centre = np.array(MIDDLE) + offset * normal
            steps = [(i - (n_blocks - 1) / 2) * SLOT_SPACING for i in range(n_blocks)]
            candidates.append(np.array([centre + s * direction for s in steps]))
    return candidates


def line_angle_ok(line: str, angle: float) -> bool:
    """Whether a line at `angle` (degrees in [0, 180)) counts as `line`."""
    if line == "horizontal":
        return min(angle, 180.0 - angle) <= tol.LINE_AXIS_ANGLE
    if line == "vertical":
        return abs(angle - 90.0) <= tol.LINE_AXIS_ANGLE
    low, high = tol.LINE_DIAGONAL_ANGLE
    return low <= angle <= high or 180.0 - high <= angle <= 180.0 - low


class Line(TemplateBase):
    id = "line"
    text = "Put all the blocks in a {line} line"
    seen_instruction = False
    slots = {"line": "line"}

    def layout(self, rng: np.random.Generator, vocab: Vocabulary) -> Layout:
        line = choose(rng, vocab.lines)
        blocks, bowls = pick_layout_colors(rng, vocab, blocks=(tol.LINE_MIN_BLOCKS, 4),
                                           bowls=(0, 1))
        return Layout(blocks, bowls, {"line": line})

    def resolve(self, layout: Layout, scene: SceneSpec) -> Sample | None:
        a = layout.attributes
        slots = candidate_slots(a["line"], len(scene.names("block")))
        if not any(all(is_clear(scene, p) for p in candidate) for candidate in slots):
            return None
        goal = LineGoal(tuple(scene.names("block")), a["line"])
        return Sample(self.instruction(a), a, scene, goal)

    def judge(self, goal: LineGoal, final: SceneState) -> tuple[bool, str]:
        ok, reason = checks.every(checks.on_table(final, block) for block in goal.blocks)
        if not ok:
            return False, reason
        points = np.array([checks.xy(final, block) for block in goal.blocks])
        spacing = min(
            float(np.linalg.norm(points[i] - points[j]))
            for i in range(len(points))
            for j in range(i + 1, len(points))
        )
        if spacing < tol.LINE_MIN_SPACING:
            return False, f"two blocks are {spacing:.3f} m apart (needs >= {tol.LINE_MIN_SPACING})"
        centred = points - points.mean(axis=0)
        _, _, axes = np.linalg.svd(centred)
        residual = float(np.max(np.abs(centred @ axes[1])))
        if residual > tol.LINE_MAX_RESIDUAL:
            needs = f"needs <= {tol.LINE_MAX_RESIDUAL}"
            return False, f"blocks stray {residual:.3f} m from a line ({needs})"
        angle = float(np.degrees(np.arctan2(axes[0][1], axes[0][0]))) % 180.0
        if not line_angle_ok(goal.line, angle):
            return False, f"the line runs at {angle:.0f} deg, not {goal.line}"
        return True, f"{len(points)} blocks in a {goal.line} line at {angle:.0f} deg"

    def movers(self, goal: LineGoal) -> tuple[str, ...]:
        return goal.blocks

    def program(self, attributes: Mapping[str, str]) -> str:
        directions = [list(d) for d in LINE_DIRECTIONS[attributes["line"]]]
        return lines(
            BLOCK_NAMES,
            "obj_positions = [get_obj_pos(name) for name in get_obj_names()]",
            f"line_directions = {directions}",
            "best_slots, best_clearance = None, -1.0",
            "for dx, dy in line_directions:",
            "    direction, normal = np.array([dx, dy]), np.array([-dy, dx])",
            f"    for offset in {list(OFFSETS)}:",
            f"        centre = np.array({list(MIDDLE)}) + offset * normal",
            "        steps = [(i - (len(block_names) - 1) / 2) * "
            f"{SLOT_SPACING} for i in range(len(block_names))]",
            "        slots = [centre + step * direction for step in steps]",
            "        clearance = min([np.linalg.norm(slot - pos) for slot in slots "
            "for pos in obj_positions])",
            "        if clearance > best_clearance:",
            "            best_slots, best_clearance = slots, clearance",
            "for block_name, slot in zip(block_names, best_slots):",
            "    put_first_on_second(block_name, slot)",
        )

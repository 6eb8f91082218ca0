"""The robustness suites: table6's episodes, each changed in one way (docs/suites.md).

A robustness episode has the id, split, template, index and episode seed of the table6
episode it comes from, so every score pairs with its standard one. What it changes is
drawn from streams of its own (the episode seed mixed with a constant), never from the
scene's draws, so the episode underneath is table6's exactly:

- `paraphrase`: the instruction in one of the template's held-out wordings
  (`tasks/paraphrase.py`); scene, goal and checker unchanged.
- `clutter`: `CLUTTER_OBJECTS` more blocks or bowls of names the scene lacks (fewer on
  the few tables with no room for two: docs/suites.md has the counts). The template
  resolves its goal again on the cluttered scene, and the clutter is kept only when the
  instruction still asks to move exactly the same objects (so a clutter block never joins
  "all the blocks") and the goal does not hold at rest; the checker's strict grading then
  fails any episode that moves a clutter block.
- `noise_<σ>mm`: the episode carries σ, and the robot API adds seeded Gaussian noise of
  that σ to every position it reports (`PerceptionNoise`); the checker, on ground truth,
  is unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from capbench.core.errors import SceneError
from capbench.core.scene import (
    BLOCK_SIZE,
    BOWL_DIAMETER,
    SPAWN_MIN_SEPARATION,
    ObjectKind,
    ObjectSpec,
    SceneSpec,
)
from capbench.tasks import tolerances as tol
from capbench.tasks.base import Episode, resting_state
from capbench.tasks.paraphrase import paraphrase
from capbench.tasks.registry import get_template
from capbench.tasks.scenes import Layout
from capbench.tasks.vocab import ALL_COLORS, PLACE_POSITIONS, ROBUSTNESS_SUITES, SPLIT_VOCAB

# The suites of unchanged episodes (Fig. 2's are Table VI's), which a robustness run pairs with.
STANDARD_SUITES: tuple[str, ...] = ("table6", "fig2")
CLUTTER_OBJECTS = 2
# Clutter stands anywhere on the workspace (less a margin), as far from the objects the
# robot picks and from where it puts them as the standard scenes' spawn rule keeps objects
# apart (closer, the gripper's open fingers catch a bowl's rim or a block beside the one
# it picks: measured, docs/suites.md), and from every other object at least
# `CLUTTER_SEPARATION`, never less than their footprints' radii and `CLUTTER_GAP`.
CLUTTER_X = (-0.28, 0.28)
CLUTTER_Y = (-0.78, -0.22)
CLUTTER_SEPARATION = 0.12
CLUTTER_GAP = 0.02
_RADIUS: dict[ObjectKind, float] = {"block": BLOCK_SIZE * 0.75, "bowl": BOWL_DIAMETER / 2}
# Draws of clutter (kinds, colours, positions) before an episode gives up.
CLUTTER_ATTEMPTS = 300
CLUTTER_STREAM = 0xC1A7
NOISE_STREAM = 0x7015E


@dataclass(frozen=True)
class Perturbation:
    """What a robustness suite changes in each standard episode."""

    paraphrase: bool = False
    clutter: int = 0
    noise_sigma_m: float = 0.0

    @property
    def description(self) -> str:
        if self.paraphrase:
            return "the instruction in held-out wordings"
        if self.clutter:
            return f"{self.clutter} extra blocks or bowls the checker requires left untouched"
        return f"Gaussian noise, sigma {self.noise_sigma_m * 1000:g} mm per axis, on positions"


PERTURBATIONS: dict[str, Perturbation] = {
    "paraphrase": Perturbation(paraphrase=True),
    "clutter": Perturbation(clutter=CLUTTER_OBJECTS),
    "noise_5mm": Perturbation(noise_sigma_m=0.005),
    "noise_10mm": Perturbation(noise_sigma_m=0.010),
    "noise_20mm": Perturbation(noise_sigma_m=0.020),
}
assert tuple(PERTURBATIONS) == ROBUSTNESS_SUITES, "vocab and suites disagree"


def noise_sigma(suite: str) -> float:
    """The perception noise σ of a suite's episodes (0 for every suite but noise ones)."""
    found = PERTURBATIONS.get(suite)
    return 0.0 if found is None else found.noise_sigma_m


def perturb(episode: Episode) -> Episode:
    """The episode as its suite changes it (unchanged for a standard suite)."""
    change = PERTURBATIONS.get(episode.suite)
    if change is None:
        return episode
    if change.paraphrase:
        return replace(episode, instruction=paraphrase(
            episode.template, episode.seed, dict(episode.attributes)))
    if change.clutter:
        return add_clutter(episode, change.clutter)
    return replace(episode, perception_noise_m=change.noise_sigma_m)


def add_clutter(episode: Episode, most: int) -> Episode:
    """The episode with `most` more objects that leave its instruction's meaning alone, or
    fewer where a full table has no room for them (none at all on a very few)."""
    template = get_template(episode.template)
    # The layout is the first thing a template draws from the episode's generator, so a
    # fresh generator of the same seed gives the episode's own layout again.
    layout = template.layout(np.random.default_rng(episode.seed), SPLIT_VOCAB[episode.split])
    if dict(layout.attributes) != dict(episode.attributes):
        raise SceneError(f"template {episode.template!r} draws before its layout, so the "
                         f"clutter suite cannot rebuild episode {episode.id}'s layout")
    movers = template.movers(episode.goal)
    rest = resting_state(episode.scene)
    targets = [tuple(p) for p in template.targets(episode.goal, rest).values() if p is not None]
    clear = [*layout.keep_clear, *PLACE_POSITIONS.values()]
    busy = [*targets, *((o.x, o.y) for o in episode.scene.objects if o.name in movers)]
    rng = np.random.default_rng([episode.seed, CLUTTER_STREAM])
    for count in range(most, 0, -1):
        for _ in range(CLUTTER_ATTEMPTS):
            scene = _cluttered(rng, episode, count, clear, busy)
            if scene is None:
                continue
            cluttered = Layout(tuple(o.color for o in scene.objects if o.kind == "block"),
                               tuple(o.color for o in scene.objects if o.kind == "bowl"),
                               layout.attributes, layout.keep_clear)
            sample = template.resolve(cluttered, scene)
            if (sample is not None and sample.instruction == episode.instruction
                    and template.movers(sample.goal) == movers
                    and not template.judge(sample.goal, resting_state(scene))[0]):
                return replace(episode, scene=scene, goal=sample.goal)
    return episode


def _cluttered(rng: np.random.Generator, episode: Episode, count: int,
               clear: list[tuple[float, float]],
               busy: list[tuple[float, float]]) -> SceneSpec | None:
    """One draw: `count` new objects of unused names, placed apart from everything, each
    inserted at a random place among the objects of its kind (so the object list's order
    does not tell clutter from the rest)."""
    objects = list(episode.scene.objects)
    taken = {o.name for o in objects}
    for _ in range(count):
        kind: ObjectKind = "block" if rng.integers(2) == 0 else "bowl"
        free = [c for c in ALL_COLORS if f"{c} {kind}" not in taken]
        if not free:
            return None
        color = free[int(rng.integers(len(free)))]
        tries = np.round(rng.uniform((CLUTTER_X[0], CLUTTER_Y[0]), (CLUTTER_X[1], CLUTTER_Y[1]),
                                     size=(tol.MAX_SPAWN_TRIES, 2)), 4)
        fits = np.flatnonzero(_apart(tries, kind, objects, clear, busy))
        if not fits.size:
            return None
        x, y = (float(v) for v in tries[fits[0]])
        same = [i for i, o in enumerate(objects) if o.kind == kind]
        start = same[0] if same else (0 if kind == "block" else len(objects))
        slot = start + int(rng.integers(len(same) + 1))
        objects.insert(slot, ObjectSpec(f"{color} {kind}", kind, color, x, y))
        taken.add(f"{color} {kind}")
    return SceneSpec(objects=tuple(objects))


def _apart(points: np.ndarray, kind: ObjectKind, objects: list[ObjectSpec],
           clear: list[tuple[float, float]], busy: list[tuple[float, float]]) -> np.ndarray:
    """Which of `points` (k, 2) keep their distance from every object, kept-clear point
    (named places) and busy point (the movers and their targets)."""
    def far(spots: Sequence[tuple[float, float]], need: float | np.ndarray) -> np.ndarray:
        at = np.array(spots, dtype=float).reshape(-1, 2)
        return (np.linalg.norm(points[:, None, :] - at[None, :, :], axis=2) >= need).all(axis=1)

    need = np.array([_separation(kind, o.kind) for o in objects])
    return (far([(o.x, o.y) for o in objects], need) & far(clear, tol.TARGET_CLEARANCE)
            & far(busy, SPAWN_MIN_SEPARATION))


def _separation(a: ObjectKind, b: ObjectKind) -> float:
    """How far apart clutter keeps from an object: `CLUTTER_SEPARATION`, and never less
    than their footprints' radii and `CLUTTER_GAP` (two bowls' rims)."""
    return max(CLUTTER_SEPARATION, _RADIUS[a] + _RADIUS[b] + CLUTTER_GAP)


@dataclass(frozen=True)
class PerceptionNoise:
    """Seeded Gaussian noise on what the robot API perceives of an episode.

    Each object's reported xy is off by an offset drawn from N(0, σ²) per axis. The offset
    holds while the scene stands still (asking again, or averaging many asks, cannot
    remove it) and is drawn anew after every robot action, as a new look at a changed
    scene would be. The same episode and the same actions give the same offsets.
    """

    sigma_m: float
    seed: int

    def offset(self, index: int, epoch: int) -> np.ndarray:
        """The xy offset of the scene's object `index` after `epoch` robot actions."""
        rng = np.random.default_rng([self.seed, NOISE_STREAM, index, epoch])
        return rng.normal(0.0, self.sigma_m, size=2)

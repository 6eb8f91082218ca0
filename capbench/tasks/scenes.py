"""Scene sampling and the geometry samplers use to reject ambiguous draws.

A template first decides its `Layout` (how many blocks and bowls, their colours, the
instruction's words); only then are positions drawn, and only positions are redrawn
when the instruction would be ambiguous, so a rejection never shrinks a scene
(docs/tasks.md, "Scene sizes"). Objects spawn uniformly in the spawn box, at least
`SPAWN_MIN_SEPARATION` apart, with a bounded number of tries (a scene that cannot be
placed is a rejected draw, never a hang). Positions are rounded to 0.1 mm so episodes
print and serialise exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from capbench.core.scene import (
    SPAWN_MIN_SEPARATION,
    SPAWN_X,
    SPAWN_Y,
    ObjectKind,
    ObjectSpec,
    SceneSpec,
)
from capbench.tasks import tolerances as tol
from capbench.tasks.vocab import Vocabulary

Point = tuple[float, float]

T = TypeVar("T")


@dataclass(frozen=True)
class Layout:
    """What a scene holds, decided before any position: block and bowl colours (in the
    order the object list names them), the instruction's attributes, and the points that
    must stay clear (where a block is to go)."""

    blocks: tuple[str, ...]
    bowls: tuple[str, ...]
    attributes: Mapping[str, str] = field(default_factory=dict)
    keep_clear: tuple[Point, ...] = ()


def choose(rng: np.random.Generator, options: Sequence[T]) -> T:
    """One of `options`, uniformly (one `rng.integers` draw, so sampled episodes stay pinned)."""
    return options[int(rng.integers(len(options)))]


def pick_colors(rng: np.random.Generator, vocab: Vocabulary, n: int) -> list[str]:
    """`n` distinct colours of the split's palette."""
    picks = rng.choice(len(vocab.colors), size=n, replace=False)
    return [vocab.colors[int(i)] for i in picks]


def spawn_points(
    rng: np.random.Generator, n: int, keep_clear: Iterable[Point] = ()
) -> list[Point] | None:
    """`n` points in the spawn box, apart and clear of `keep_clear`; None if stuck."""
    clear = [(float(x), float(y)) for x, y in keep_clear]
    placed: list[Point] = []
    for _ in range(n):
        # All tries of one object come from one draw; the first apart from the rest is taken.
        tries = np.round(rng.uniform((SPAWN_X[0], SPAWN_Y[0]), (SPAWN_X[1], SPAWN_Y[1]),
                                     size=(tol.MAX_SPAWN_TRIES, 2)), 4).tolist()
        point = next((p for p in tries if _apart(p, placed, clear)), None)
        if point is None:
            return None
        placed.append((point[0], point[1]))
    return placed


def arrange(points: Sequence[Point], blocks: Sequence[str], bowls: Sequence[str]) -> SceneSpec:
    """Blocks then bowls of the given colours at `points`, in that order."""
    kinds: list[tuple[ObjectKind, str]] = [("block", c) for c in blocks] + [
        ("bowl", c) for c in bowls
    ]
    return SceneSpec(objects=tuple(
        ObjectSpec(f"{color} {kind}", kind, color, x, y)
        for (kind, color), (x, y) in zip(kinds, points, strict=True)))


def spawn(
    rng: np.random.Generator,
    blocks: Sequence[str],
    bowls: Sequence[str] = (),
    keep_clear: Iterable[Point] = (),
) -> SceneSpec | None:
    """Blocks then bowls of the given colours, apart and clear of `keep_clear`; None if stuck."""
    points = spawn_points(rng, len(blocks) + len(bowls), keep_clear)
    return None if points is None else arrange(points, blocks, bowls)


def _apart(point: Sequence[float], placed: Sequence[Point], clear: Sequence[Point]) -> bool:
    """Whether `point` keeps its distance from every placed object and every kept-clear point."""
    x, y = point
    return all(math.hypot(x - a, y - b) >= SPAWN_MIN_SEPARATION for a, b in placed) and all(
        math.hypot(x - a, y - b) >= tol.TARGET_CLEARANCE for a, b in clear)


def pick_layout_colors(
    rng: np.random.Generator, vocab: Vocabulary, blocks: Sequence[int], bowls: Sequence[int]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Block and bowl colours, their counts drawn uniformly from `blocks` and `bowls`.

    Colours are drawn without replacement in random order (as CaP's demo draws them), so
    the object list's order says nothing about the scene.
    """
    block_colors = pick_colors(rng, vocab, choose(rng, blocks))
    bowl_colors = pick_colors(rng, vocab, choose(rng, bowls))
    return tuple(block_colors), tuple(bowl_colors)


def positions(scene: SceneSpec, kind: ObjectKind | None = None) -> dict[str, np.ndarray]:
    """Initial xy of the scene's objects (of one kind), by name, in spawn order."""
    return {
        o.name: np.array([o.x, o.y]) for o in scene.objects if kind is None or o.kind == kind
    }


def reachable(point: Sequence[float] | np.ndarray) -> bool:
    """Whether a target point lies in the square the sampler promises targets fall in."""
    x, y = float(point[0]), float(point[1])
    return (
        tol.REACHABLE_X[0] <= x <= tol.REACHABLE_X[1]
        and tol.REACHABLE_Y[0] <= y <= tol.REACHABLE_Y[1]
    )


def is_clear(
    scene: SceneSpec, point: Sequence[float] | np.ndarray, exclude: Iterable[str] = ()
) -> bool:
    """Whether no object (but those excluded) lies within `TARGET_CLEARANCE` of `point`."""
    skip = set(exclude)
    target = np.asarray(point, dtype=float)
    return all(
        np.hypot(o.x - target[0], o.y - target[1]) >= tol.TARGET_CLEARANCE
        for o in scene.objects
        if o.name not in skip
    )


def unique_extreme(values: Sequence[float], largest: bool) -> int | None:
    """Index of the largest (smallest) value if it beats the runner-up by `RELATION_MARGIN`."""
    order = np.argsort(values)
    if largest:
        order = order[::-1]
    if len(values) > 1 and abs(values[order[0]] - values[order[1]]) < tol.RELATION_MARGIN:
        return None
    return int(order[0])

"""Scene sampling and the geometry samplers use to reject ambiguous draws.

Objects spawn uniformly in the spawn box, at least `SPAWN_MIN_SEPARATION` apart, with a
bounded number of tries (a scene that cannot be placed is a rejected draw, never a hang).
Positions are rounded to 0.1 mm so episodes print and serialise exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TypeVar

import numpy as np

from capbench.scene import (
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


def choose(rng: np.random.Generator, options: Sequence[T]) -> T:
    """One of `options`, uniformly (one `rng.integers` draw, so sampled episodes stay pinned)."""
    return options[int(rng.integers(len(options)))]


def pick_colors(rng: np.random.Generator, vocab: Vocabulary, n: int) -> list[str]:
    """`n` distinct colours of the split's palette."""
    picks = rng.choice(len(vocab.colors), size=n, replace=False)
    return [vocab.colors[int(i)] for i in picks]


def spawn(
    rng: np.random.Generator,
    blocks: Sequence[str],
    bowls: Sequence[str] = (),
    keep_clear: Iterable[Point] = (),
) -> SceneSpec | None:
    """Blocks then bowls of the given colours, apart and clear of `keep_clear`; None if stuck."""
    clear = [np.asarray(p) for p in keep_clear]
    kinds: list[tuple[ObjectKind, str]] = [("block", c) for c in blocks] + [
        ("bowl", c) for c in bowls
    ]
    placed: list[np.ndarray] = []
    objects = []
    for kind, color in kinds:
        for _ in range(tol.MAX_SPAWN_TRIES):
            point = np.round(rng.uniform((SPAWN_X[0], SPAWN_Y[0]), (SPAWN_X[1], SPAWN_Y[1])), 4)
            if all(np.linalg.norm(point - q) >= SPAWN_MIN_SEPARATION for q in placed) and all(
                np.linalg.norm(point - c) >= tol.TARGET_CLEARANCE for c in clear
            ):
                break
        else:
            return None
        placed.append(point)
        objects.append(ObjectSpec(f"{color} {kind}", kind, color, float(point[0]), float(point[1])))
    return SceneSpec(objects=tuple(objects))


def spawn_random(
    rng: np.random.Generator,
    vocab: Vocabulary,
    *,
    blocks: tuple[int, int],
    bowls: tuple[int, int],
    keep_clear: Iterable[Point] = (),
) -> SceneSpec | None:
    """`spawn` with a random number of blocks and of bowls (`[low, high)`) of random colours.

    Draws in a fixed order (block count, block colours, bowl count, bowl colours, positions),
    so every template's episodes stay pinned.
    """
    block_colors = pick_colors(rng, vocab, int(rng.integers(*blocks)))
    bowl_colors = pick_colors(rng, vocab, int(rng.integers(*bowls)))
    return spawn(rng, block_colors, bowl_colors, keep_clear)


def spawn_block_and_bowl(
    rng: np.random.Generator, vocab: Vocabulary
) -> tuple[SceneSpec, str, str] | None:
    """1–3 blocks and 1–2 bowls, with the block to move and the bowl it is placed relative to."""
    scene = spawn_random(rng, vocab, blocks=(1, 4), bowls=(1, 3))
    if scene is None:
        return None
    block = choose(rng, scene.names("block"))
    return scene, block, choose(rng, scene.names("bowl"))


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

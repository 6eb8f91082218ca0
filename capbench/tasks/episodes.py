"""Episodes from (suite seed, split, template, index): the same inputs give the same episode
in every process, on every machine, for every strategy (so strategies pair up).

An episode's seed is a SHA-256 of those four values (never Python's salted `hash()`),
and it drives the episode's own `np.random.Generator`; nothing is seeded globally.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from capbench.core.errors import ConfigError
from capbench.tasks.base import Episode
from capbench.tasks.registry import get_template
from capbench.tasks.suites import perturb
from capbench.tasks.vocab import SPLIT_TEMPLATES, SPLIT_VOCAB, SPLITS, SUITES, Cell


def episode_seed(suite_seed: int, split: str, template: str, index: int) -> int:
    """A stable 63-bit seed for one episode."""
    key = f"capbench-episode/{suite_seed}/{split}/{template}/{index}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:8], "big") >> 1


def validate_cell(cell: Cell) -> None:
    """Raise `ConfigError` unless the split exists and evaluates the template."""
    if cell.split not in SPLITS:
        raise ConfigError(f"unknown split {cell.split!r}; valid splits: {', '.join(SPLITS)}")
    get_template(cell.template)
    if cell.template not in SPLIT_TEMPLATES[cell.split]:
        raise ConfigError(
            f"template {cell.template!r} is not evaluated on split {cell.split!r}; "
            f"that split has: {', '.join(SPLIT_TEMPLATES[cell.split])}"
        )


def suite_cells(suite: str) -> list[Cell]:
    """The cells of a named suite; an unknown name is a `ConfigError` listing the valid ones."""
    try:
        return list(SUITES[suite])
    except KeyError:
        raise ConfigError(f"unknown suite {suite!r}; valid suites: {', '.join(SUITES)}") from None


def build_episode(suite: str, seed: int, cell: Cell, index: int) -> Episode:
    """The episode `index` of `cell`; the seed ignores `suite`, so every suite's episode
    `index` of a cell is table6's, as a robustness suite changes it (`tasks/suites.py`)."""
    validate_cell(cell)
    template = get_template(cell.template)
    episode_rng_seed = episode_seed(seed, cell.split, cell.template, index)
    sample = template.sample(np.random.default_rng(episode_rng_seed), SPLIT_VOCAB[cell.split])
    return perturb(Episode(
        id=f"{cell.split}/{cell.template}/{index}",
        suite=suite,
        split=cell.split,
        template=cell.template,
        index=index,
        seed=episode_rng_seed,
        instruction=sample.instruction,
        attributes=dict(sample.attributes),
        scene=sample.scene,
        goal=sample.goal,
    ))


def build_episodes(
    suite: str, seed: int, episodes_per_cell: int, cells: Sequence[Cell] | None = None
) -> list[Episode]:
    """Episodes 0..episodes_per_cell-1 of every cell (the suite's cells unless given)."""
    if episodes_per_cell < 1:
        raise ConfigError(f"episodes_per_cell must be at least 1, got {episodes_per_cell}")
    chosen = suite_cells(suite) if cells is None else list(cells)
    for cell in chosen:
        validate_cell(cell)
    return [
        build_episode(suite, seed, cell, i) for cell in chosen for i in range(episodes_per_cell)
    ]

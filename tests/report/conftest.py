"""Fixtures for report tests: a factory of synthetic run directories."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from tests.report.synth import FIG2_CELLS, make_record, outcomes_for, write_run

RunFactory = Callable[..., Path]


@pytest.fixture
def make_run(tmp_path: Path) -> RunFactory:
    """`make_run(name, strategy, model, seed=, p=, cells=, per_cell=, **write_run options)`."""

    def factory(name: str, strategy: str, model: str, *, seed: int = 0, p: float = 0.6,
                cells: Sequence[tuple[str, str]] = FIG2_CELLS, per_cell: int = 15,
                cost: float | None = 0.001, replayed: int = 0, **options: object) -> Path:
        outcomes = outcomes_for(cells, per_cell, seed, p)
        records = [make_record(s, t, i, o, strategy=strategy, model=model, cost=cost,
                               replayed=replayed) for (s, t, i), o in outcomes.items()]
        return write_run(tmp_path / name, records, name=name, strategy=strategy, model=model,
                         **options)  # type: ignore[arg-type]

    return factory

"""Runs are named right in every format: the paired column says which run minus which, and
no two runs share a column name, even when they share a config name, strategy and model."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.report.conftest import RunFactory

REPO = Path(__file__).resolve().parents[2]


def report(*args: str, columns: int = 200) -> str:
    """`capbench report ...` as a user runs it, in a terminal `columns` wide."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": str(columns), "NO_COLOR": "1",
           "TERM": "dumb"}
    done = subprocess.run([sys.executable, "-m", "capbench", "report", *args], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture
def three_runs(make_run: RunFactory, tmp_path: Path) -> list[Path]:
    """Three runs of one config (same name, strategy and model) in three directories."""
    runs = []
    for i, p in enumerate((0.3, 0.6, 0.9)):
        made = make_run("demo", "multi_agent", "scripted", seed=i, p=p)
        runs.append(made.rename(tmp_path / f"demo-{i}"))
    return runs


@pytest.mark.parametrize("fmt", ["table", "markdown"])
def test_each_paired_column_names_the_run_it_compares_with_the_first(
        three_runs: list[Path], fmt: str) -> None:
    text = report(*map(str, three_runs), "--format", fmt)
    assert "Δ (2) − (1)" in text and "Δ (3) − (1)" in text
    assert "Δ (2) − (2)" not in text and "Δ (3) − (3)" not in text
    # the footnote says which run each number is, by its label, which holds its directory
    said = " ".join(text.split()).replace("\\", "")
    for number, run in ((2, three_runs[1]), (3, three_runs[2])):
        _, _, rest = said.partition(f"Δ ({number}) − (1) is ")
        other, _, base = rest.partition(" against ")
        assert str(run) in other and str(three_runs[0]) in base.split(";")[0], rest[:300]


def test_the_paired_columns_fit_a_narrow_terminal_with_the_right_numbers(
        three_runs: list[Path]) -> None:
    text = report(*map(str, three_runs[:2]), columns=100)
    assert "Δ (2) − (1)" in text and "Δ (2) − (2)" not in text


def test_csv_columns_are_unique_per_run(three_runs: list[Path]) -> None:
    text = report(*map(str, three_runs[:2]), "--format", "csv")
    header = next(csv.reader(io.StringIO(text)))
    assert len(header) == len(set(header)), [h for h in header if header.count(h) > 1]
    firsts = [h for h in header if h.endswith(" successes") and "strict" not in h
              and "lenient" not in h and "first-attempt" not in h and "floor" not in h]
    assert len(firsts) == 2 and all("demo-" in h for h in firsts), firsts


def test_the_same_directory_twice_still_gets_two_names(three_runs: list[Path]) -> None:
    text = report(str(three_runs[0]), str(three_runs[0]), "--format", "csv")
    header = next(csv.reader(io.StringIO(text)))
    assert len(header) == len(set(header))

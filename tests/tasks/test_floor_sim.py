"""The chance floors through `capbench run` in the simulator, on the cells where a relation
picks the block or the bowl: the shallow and random baselines stay at chance there.

Six episodes per cell (54 per baseline): enough to pool each group of cells against its
target, few enough for CI (108 episodes of one to four actions in all). The full
figures, at 50 per cell, are in docs/tasks.md ("The chance floor").
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from capbench.report import load_run
from capbench.tasks import SUITES, Cell, build_episode

from .helpers import run_kinematic

REPO = Path(__file__).resolve().parents[2]
CELLS = [c for c in SUITES["table6"] if c.template in (
    "block_direction_of_bowl", "block_distance_to_bowl", "nth_block_from_direction",
    "matching_bowls", "mismatched_bowls")]
EPISODES_PER_CELL = 6


def group(template: str) -> str:
    return template if template.endswith("bowls") else "block choice"


@pytest.mark.slow
@pytest.mark.timeout(900)  # 54 episodes; far less on idle cores, much more on a loaded machine
@pytest.mark.parametrize("strategy", ["shallow", "random"])
def test_a_baseline_through_capbench_run_stays_at_chance(strategy, tmp_path):
    cells = "[" + ", ".join(f"{c.split}/{c.template}" for c in CELLS) + "]"
    done = subprocess.run(
        [sys.executable, "-m", "capbench", "run", str(REPO / "configs" / "floor_table6.yaml"),
         "--set", f"strategy.name={strategy}", "--set", f"tasks.cells={cells}",
         "--set", f"tasks.episodes_per_cell={EPISODES_PER_CELL}", "--workers", "2",
         "--output", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=1200, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    records = load_run(tmp_path / "run").records
    assert len(records) == len(CELLS) * EPISODES_PER_CELL
    wins: dict[str, list[bool]] = {}
    disagree = []
    for record in records:
        assert record.strategy == strategy and record.usage.calls == 0
        episode = build_episode("table6", 0, Cell(record.split, record.template), record.index)
        if record.success != run_kinematic(episode, record.code or ""):
            disagree.append(record.id)
        wins.setdefault(group(record.template), []).append(record.success)
    # The simulator carries out what the program says: its verdict is the kinematic one,
    # but where two blocks tie on the shallow cue (the same distance to the bowl) settling
    # decides which the program takes.
    assert len(disagree) <= len(records) // 20, disagree
    rate = {name: sum(v) / len(v) for name, v in wins.items()}
    if strategy == "random":
        assert all(r <= 0.05 for r in rate.values()), rate
    else:
        assert rate["block choice"] <= 0.25 and rate["matching_bowls"] <= 0.2, rate
        assert rate["mismatched_bowls"] <= 0.5, rate  # the documented floor is 1/3

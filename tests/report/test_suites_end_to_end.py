"""The robustness suites through `capbench run` and `capbench report`, with the scripted
model driving cot (configs/suites/cot_scripted.yaml): each suite run is paired with the
table6 run on the same episodes, its chance floor is computed on its own episodes, and
the noise plot is drawn."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.core.data import data_dir
from capbench.results import rundir

CELLS = ["seen_attributes_seen_instructions/pick_place",
         "unseen_attributes_unseen_instructions/magnitude_direction_of_bowl"]
PER_CELL = 2
SUITES = ("table6", "paraphrase", "clutter", "noise_20mm")


def _run(tmp_path: Path, suite: str) -> Path:
    output = tmp_path / suite
    subprocess.run([sys.executable, "-m", "capbench", "run",
                    str(data_dir("configs") / "suites" / "cot_scripted.yaml"),
                    "--set", f"tasks.suite={suite}", "--set", f"name=e2e_{suite}",
                    "--set", f"tasks.episodes_per_cell={PER_CELL}",
                    "--set", f"tasks.cells={json.dumps(CELLS)}",
                    "--output", str(output), "--no-progress"],
                   check=True, capture_output=True, timeout=900)
    return output


@pytest.mark.slow
def test_suites_run_and_report_paired_with_their_floors(tmp_path: Path) -> None:
    runs = {suite: _run(tmp_path, suite) for suite in SUITES}
    records = {s: {r.id: r for r in rundir.read_records(p / rundir.EPISODES_FILE)[0]}
               for s, p in runs.items()}
    # the same episodes: ids and seeds; each suite changed what it changes
    for suite in SUITES:
        assert {(i, r.seed) for i, r in records[suite].items()} == {
            (i, r.seed) for i, r in records["table6"].items()}
    for i, r in records["paraphrase"].items():
        assert r.instruction != records["table6"][i].instruction
    assert all(len(r.scene) > len(records["table6"][i].scene)
               for i, r in records["clutter"].items())
    plot = tmp_path / "noise.png"
    result = CliRunner().invoke(app, ["report", *(str(runs[s]) for s in SUITES),
                                      "--format", "json", "--noise-plot", str(plot)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    tables = {t["suite"]: t for t in data["suites"]}
    assert set(tables) == {"paraphrase", "clutter", "noise_20mm"}
    for suite, table in tables.items():
        (entry,) = table["runs"]
        assert entry["standard_run"] == 1
        assert entry["overall"]["pairs"] == len(CELLS) * PER_CELL
        run = data["runs"][SUITES.index(suite)]
        # every attempt has a floor, computed on the suite's own episodes
        assert run["overall"]["floor"]["pairs"] == run["overall"]["n"] == len(CELLS) * PER_CELL
        for baseline in ("random", "shallow"):
            cached, _ = rundir.read_records(runs[suite] / "floor" / baseline /
                                            rundir.EPISODES_FILE)
            assert {(r.id, r.suite) for r in cached} == {(i, suite) for i in records[suite]}
    # the scripted model knows only the templates' words: every paraphrase fails
    assert tables["paraphrase"]["runs"][0]["overall"]["other_successes"] == 0
    assert data["runs"][0]["overall"]["successes"] == len(CELLS) * PER_CELL
    assert plot.read_bytes().startswith(b"\x89PNG")

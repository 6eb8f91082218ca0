"""`perception: camera` end to end: `capbench run` and `capbench report` as a user runs them,
with the oracle and with scripted cot; records and the manifest carry the detector's error;
ground-truth runs and older records are unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from capbench.core.errors import ConfigError
from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from capbench.run import runner
from capbench.run.config import parse_config
from tests.run.fakes import REPO, base_config, user_env

CLI = [sys.executable, "-c", "from capbench.cli import app; app()"]


def capbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], cwd=REPO, env=user_env(), capture_output=True,
                          text=True, timeout=600)


@pytest.mark.parametrize("config", ["oracle_camera_table6", "cot_scripted_camera"])
def test_camera_runs_end_to_end_and_the_report_says_what_it_measures(tmp_path: Path,
                                                                     config: str) -> None:
    out = tmp_path / config
    run = capbench("run", f"configs/perception/{config}.yaml", "--limit", "4", "--output",
                   str(out), "--no-progress")
    assert run.returncode == 0, run.stderr
    records = rundir.read_records(out / rundir.EPISODES_FILE)[0]
    assert len(records) == 4 and all(r.outcome == "success" for r in records), [
        r.reason for r in records]
    for record in records:
        assert record.perception is not None and record.perception.frames >= 1
        assert record.perception.first_view["block"].missed == 0
    manifest = json.loads((out / rundir.MANIFEST_FILE).read_text())
    summary = manifest["perception"]
    assert summary["episodes"] == 4
    blocks = summary["kinds"]["block"]
    assert blocks["objects"] == sum(r.perception.first_view["block"].objects for r in records
                                    if r.perception)
    assert 0 < blocks["median_mm"] <= blocks["p95_mm"] <= blocks["max_mm"] < 5
    report = capbench("report", str(out), "--format", "markdown")
    assert report.returncode == 0, report.stderr
    assert "· camera" in report.stdout
    assert "measures the detector" in report.stdout
    assert f"blocks: median {blocks['median_mm']} mm" in report.stdout
    data = json.loads(capbench("report", str(out), "--format", "json").stdout)
    assert data["runs"][0]["perception"] == "camera"
    assert data["runs"][0]["detector"]["kinds"]["block"] == blocks


def test_ground_truth_runs_record_no_perception(tmp_path: Path) -> None:
    config = parse_config(base_config(tmp_path))
    assert config.perception == "ground_truth"
    summary = runner.run(config, limit=2, progress=False)
    records = rundir.read_records(summary.directory / rundir.EPISODES_FILE)[0]
    assert [r.perception for r in records] == [None, None]
    assert summary.manifest.perception is None


def test_a_record_written_before_perception_existed_reads_as_ground_truth() -> None:
    record = EpisodeRecord(id="s/t/0", suite="table6", split="s", template="t", index=0, seed=1,
                           instruction="x", scene=[], strategy="oracle", model="oracle",
                           outcome="success", success=True, reason="ok")
    data = json.loads(record.model_dump_json())
    del data["perception"]
    assert EpisodeRecord.model_validate(data).perception is None


def test_an_unknown_perception_names_the_field_and_the_choices(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"perception = 'lidar'.*'ground_truth' or 'camera'"):
        parse_config(base_config(tmp_path, perception="lidar"))


def test_changing_perception_is_a_config_change_a_resume_refuses(tmp_path: Path) -> None:
    from capbench.run.config import config_diff

    ground = parse_config(base_config(tmp_path)).resolved()
    camera = parse_config(base_config(tmp_path, perception="camera")).resolved()
    assert config_diff(ground, camera) == ["perception: 'ground_truth' -> 'camera'"]


def test_the_manifest_summary_adds_up_the_episodes_figures() -> None:
    from capbench.results.record import KindScore, PerceptionRecord
    from capbench.results.rundir import PerceptionSummary

    def view(errors: list[float], missed: int = 0, false: int = 0) -> dict[str, KindScore]:
        return {"block": KindScore(objects=len(errors) + missed, missed=missed,
                                   false_detections=false, errors_mm=errors)}

    records = [
        PerceptionRecord(frames=2, cpu_s=0.1, first_view=view([1.0, 3.0]),
                         every_view=view([1.0, 3.0, 2.0], missed=1)),
        PerceptionRecord(frames=1, cpu_s=0.2, first_view=view([2.0], missed=1, false=1),
                         every_view=view([2.0], missed=1, false=1)),
        PerceptionRecord(),  # an episode whose API was never asked
    ]
    summary = PerceptionSummary.of(records)
    assert (summary.episodes, summary.frames, summary.cpu_s) == (2, 3, 0.3)
    first = summary.kinds["block"]
    assert (first.objects, first.missed, first.false_detections) == (4, 1, 1)
    assert (first.median_mm, first.max_mm) == (2.0, 3.0) and 2.0 < first.p95_mm < 3.0
    every = summary.every_view["block"]
    assert (every.objects, every.missed) == (6, 2) and every.median_mm == 2.0

"""Floors made by real runs of the no-model baselines in the simulator: computed by
`capbench report` for the episodes it lacks, and the shipped files by `capbench floor build`."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.core.versions import PHYSICS_VERSION, SUITE_VERSION
from capbench.report import floor
from capbench.report.floor import FLOOR_BASELINES, read_floor_file, scene_digest
from capbench.results import rundir
from capbench.results.record import EpisodeRecord, ObjectRecord
from capbench.tasks import Episode, build_episodes

CELL = "unseen_attributes_seen_instructions/nth_block_from_direction"


def _oracle_run(tmp_path: Path, seed: int, per_cell: int) -> Path:
    """An oracle run of one Fig. 2 cell at a suite seed no shipped floor covers."""
    config = tmp_path / "oracle.yaml"
    config.write_text(
        "name: oracle_floor\nstrategy: {name: oracle}\n"
        f"tasks: {{suite: fig2, seed: {seed}, episodes_per_cell: {per_cell}, "
        f"cells: ['{CELL}']}}\n")
    output = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "capbench", "run", str(config), "--output",
                    str(output), "--workers", "1", "--no-progress"],
                   check=True, capture_output=True, timeout=600)
    return output


def _report(*args: str) -> tuple[dict, str]:
    result = CliRunner().invoke(app, ["report", *args, "--format", "json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), result.stderr


@pytest.mark.slow
def test_report_computes_missing_floors_in_the_sim_and_caches_them(tmp_path: Path) -> None:
    run = _oracle_run(tmp_path, seed=4242, per_cell=2)
    untouched = tmp_path / "untouched"
    shutil.copytree(run, untouched)
    data, said = _report(str(run))
    for baseline in FLOOR_BASELINES:
        assert f"computing the {baseline} floor of 2 episodes" in " ".join(said.split())
        cached, _ = rundir.read_records(run / "floor" / baseline / rundir.EPISODES_FILE)
        recorded, _ = rundir.read_records(run / rundir.EPISODES_FILE)
        assert sorted((r.id, r.seed, r.strategy) for r in cached) == sorted(
            (r.id, r.seed, baseline) for r in recorded)
        assert {(r.suite_version, r.physics_version) for r in cached} == {
            (SUITE_VERSION, PHYSICS_VERSION)}
    cell = next(c for c in data["runs"][0]["cells"] if f"{c['split']}/{c['template']}" == CELL)
    assert cell["floor"]["pairs"] == 2 and cell["floor"]["attempts"] == 2
    assert data["runs"][0]["floor_missing"] == 0
    again, said = _report(str(run))
    assert "computing" not in said and again["runs"][0]["cells"] == data["runs"][0]["cells"]
    # A cache of another config (here: renamed by hand) is made anew.
    stale = run / "floor" / FLOOR_BASELINES[0]
    config = (stale / rundir.CONFIG_FILE).read_text()
    assert f"name: floor_{FLOOR_BASELINES[0]}\n" in config
    (stale / rundir.CONFIG_FILE).write_text(
        config.replace(f"name: floor_{FLOOR_BASELINES[0]}\n", "name: another\n"))
    (stale / rundir.EPISODES_FILE).write_text(
        (stale / rundir.EPISODES_FILE).read_text().splitlines()[0] + "\n")
    remade, said = _report(str(run))
    assert "is stale" in said and "computing it anew" in " ".join(said.split())
    assert remade["runs"][0]["cells"] == data["runs"][0]["cells"]
    skipped, said = _report(str(untouched), "--no-floor")
    assert "computing" not in said and not (untouched / "floor").exists()
    assert "not computed (--no-floor)" in skipped["runs"][0]["floor_gap"]


@pytest.mark.slow
def test_floor_build_writes_the_floor_file_a_report_reads(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """`capbench floor build` on a tiny suite: the file holds each episode's id, seed,
    versions and verdicts; a report then takes its floors from it without computing."""
    folder, runs = tmp_path / "floors", tmp_path / "runs"
    command = ["floor", "build", "--suite", "fig2", "--episodes-per-cell", "1", "--runs",
               str(runs), "--output", str(folder)]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 0, result.output
    episodes = {e.id: e.seed for e in build_episodes("fig2", 0, 1)}
    for baseline in FLOOR_BASELINES:
        path = folder / f"{baseline}.jsonl"
        header, lines = read_floor_file(path.read_text(), str(path))
        assert (header.baseline, header.suite, header.suite_seed, header.episodes) == (
            baseline, "fig2", 0, 6)
        assert {e.id: e.seed for e in lines} == episodes
        assert {(e.suite_version, e.physics_version) for e in lines} == {
            (SUITE_VERSION, PHYSICS_VERSION)}
        run_records, _ = rundir.read_records(
            runs / f"fig2_seed0_{baseline}" / rundir.EPISODES_FILE)
        assert {e.id: (e.success, e.lenient, e.scene) for e in lines} == {
            r.id: (r.success, r.lenient, scene_digest(r)) for r in run_records}
    before = (folder / "random.jsonl").read_text()
    assert CliRunner().invoke(app, command).exit_code == 0  # resumes: nothing new to run
    assert (folder / "random.jsonl").read_text().splitlines()[1:] == before.splitlines()[1:]

    # The shallow run itself, reported as if it were a model's run, against those files.
    monkeypatch.setattr(floor, "shipped_floor_path", lambda b: folder / f"{b}.jsonl")
    floor.shipped_floors.cache_clear()
    try:
        data, said = _report(str(runs / "fig2_seed0_shallow"), "--no-floor")
    finally:
        floor.shipped_floors.cache_clear()
    assert data["runs"][0]["floor_missing"] == 0 and "computing" not in said
    overall = data["runs"][0]["overall"]
    assert overall["floor"]["pairs"] == 6 and overall["above_floor"] is False


def _as_record(episode: Episode) -> EpisodeRecord:
    """The record fields a scene digest reads, from a freshly sampled episode."""
    return EpisodeRecord(
        id=episode.id, suite=episode.suite, split=episode.split, template=episode.template,
        index=episode.index, seed=episode.seed, instruction=episode.instruction,
        scene=[ObjectRecord.from_spec(o) for o in episode.scene.objects], strategy="none",
        model="none", outcome="failure", success=False, reason="")


def test_the_shipped_floors_are_of_this_capbench() -> None:
    """The shipped files cover Table VI at suite seed 0 (at least Fig. 2's 15 per cell)
    under this capbench's suite and physics versions and its scenes: after a suite or
    physics change, `capbench floor build` must run."""
    for baseline in FLOOR_BASELINES:
        path = floor.shipped_floor_path(baseline)
        assert path.is_file(), f"{path} is missing: run `capbench floor build`"
        header, lines = read_floor_file(path.read_text(), str(path))
        assert (header.suite, header.suite_seed) == ("table6", 0)
        assert header.episodes_per_cell >= 15 and header.episodes == len(lines)
        episodes = build_episodes("table6", 0, header.episodes_per_cell)
        assert {e.id: e.seed for e in lines} == {e.id: e.seed for e in episodes}
        scenes = {e.id: scene_digest(_as_record(e)) for e in episodes}
        changed = [e.id for e in lines if e.scene != scenes[e.id]]
        assert not changed, (f"{path}: {len(changed)} scenes changed (e.g. {changed[0]}): "
                             "run `capbench floor build`")
        stale = {(e.suite_version, e.physics_version) for e in lines} - {
            (SUITE_VERSION, PHYSICS_VERSION)}
        assert not stale, f"{path} is of versions {stale}: run `capbench floor build`"

"""Running and resuming as a user does, through the CLI: fresh directories per run, a
run's name for its newest run, `capbench resume DIR`, and the hint every stop prints."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
import yaml

from capbench.results import rundir
from tests.run.fakes import (
    REPO,
    base_config,
    capbench,
    resume_hint,
    start_capbench,
    tree_bytes,
    write_config,
)


def oracle_config(tmp_path: Path, **tasks: object) -> Path:
    """The small oracle config (6 fig2 cells), without an output dir: runs get fresh ones."""
    raw = base_config(tmp_path, tasks=dict(tasks))
    del raw["output"]
    return write_config(tmp_path / "oracle.yaml", raw)


def records(directory: Path) -> list:
    return rundir.read_records(directory / rundir.EPISODES_FILE)[0]


def manifest(directory: Path) -> dict:
    return json.loads((directory / rundir.MANIFEST_FILE).read_text())


def wait_for_records(directory: Path, n: int, process, timeout_s: float = 300) -> None:
    deadline = time.monotonic() + timeout_s
    episodes = directory / rundir.EPISODES_FILE
    while not episodes.exists() or episodes.read_bytes().count(b"\n") < n:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, f"fewer than {n} episodes after {timeout_s} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_the_same_config_runs_twice_and_report_and_show_read_its_newest_run(
    tmp_path: Path,
) -> None:
    config = oracle_config(tmp_path)
    first = capbench("run", str(config), "--limit", "2", "--no-progress", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    second = capbench("run", str(config), "--limit", "3", "--no-progress", cwd=tmp_path)
    assert second.returncode == 0, second.stderr  # it used to exit 1: "already holds a run"
    runs = sorted((tmp_path / "results" / "test").iterdir())
    assert len(runs) == 2 and [len(records(r)) for r in runs] == [2, 3]
    assert "tables: capbench report results/test/" in " ".join(second.stdout.split())

    report = capbench("report", "results/test", "--format", "json", cwd=tmp_path)
    assert report.returncode == 0, report.stderr
    (run,) = json.loads(report.stdout)["runs"]
    assert (tmp_path / run["path"]).resolve() == runs[1].resolve()  # the newest
    episode = records(runs[1])[2].id
    show = capbench("show", "results/test", episode, cwd=tmp_path)
    assert show.returncode == 0 and episode in show.stdout, show.stderr

    exact = capbench("run", str(config), "--limit", "1", "-o", str(runs[0]), "--no-progress",
                     cwd=tmp_path)
    assert exact.returncode == 1 and "already holds a run" in exact.stderr  # -o means DIR


@pytest.mark.slow
def test_a_complete_run_resumed_changes_not_a_byte(tmp_path: Path) -> None:
    config = oracle_config(tmp_path)
    directory = tmp_path / "done"
    assert capbench("run", str(config), "--limit", "2", "-o", str(directory),
                    "--no-progress").returncode == 0
    before = tree_bytes(directory)
    time.sleep(1.1)  # a rewritten timestamp would differ
    for args in (["resume", str(directory)], ["run", "--resume", "-o", str(directory)],
                 ["run", str(config), "--resume", "-o", str(directory)]):
        done = capbench(*args, "--no-progress")
        assert done.returncode == 0, done.stderr
        assert "nothing to run, nothing changed" in " ".join(done.stdout.split())
        assert tree_bytes(directory) == before


@pytest.mark.slow
def test_a_resume_with_a_changed_field_is_refused_naming_it(tmp_path: Path) -> None:
    config = oracle_config(tmp_path)
    directory = tmp_path / "run"
    assert capbench("run", str(config), "--limit", "1", "-o", str(directory),
                    "--no-progress").returncode == 0
    before = tree_bytes(directory)
    changed = capbench("resume", str(directory), "--set", "tasks.seed=7", "--no-progress")
    assert changed.returncode == 1
    assert "tasks.seed: 0 -> 7" in changed.stderr
    other = write_config(tmp_path / "other.yaml",
                         {**yaml.safe_load(config.read_text()),
                          "tasks": {"suite": "fig2", "episodes_per_cell": 4, "seed": 0}})
    refused = capbench("run", str(other), "--resume", "-o", str(directory), "--no-progress")
    assert refused.returncode == 1
    assert "tasks.episodes_per_cell: 1 -> 4" in refused.stderr
    assert tree_bytes(directory) == before
    name = capbench("resume", str(tmp_path / "nothing-here"))
    assert name.returncode == 1 and "not a run directory" in name.stderr


@pytest.mark.slow
def test_ctrl_c_prints_the_exact_command_that_resumes_that_directory(tmp_path: Path) -> None:
    # The trap: a complete run of the same config exists under results/<name>, and
    # the hint after Ctrl-C on `-o DIR` resumed that one instead, rewriting its end time.
    config = oracle_config(tmp_path, episodes_per_cell=3)
    complete = capbench("run", str(config), "--limit", "2", "--no-progress", cwd=tmp_path)
    assert complete.returncode == 0, complete.stderr
    (other,) = (tmp_path / "results" / "test").iterdir()
    untouched = tree_bytes(other)

    directory = tmp_path / "mine"
    process = start_capbench("run", str(config), "-o", str(directory), "--no-progress",
                             cwd=tmp_path)
    wait_for_records(directory, 2, process)
    os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    hint = resume_hint(err)
    assert hint == ["resume", "mine"]  # relative to where the user is
    assert manifest(directory)["status"] == "interrupted"
    interrupted = [r for r in records(directory) if r.failure_kind == "interrupted"]
    assert all(r.outcome == "infra_error" for r in interrupted)

    resumed = capbench(*hint, "--no-progress", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    final = records(directory)
    assert len(final) == len({r.id for r in final}) == 18
    assert all(r.outcome == "success" for r in final)
    assert tree_bytes(other) == untouched
    invocations = manifest(directory)["invocations"]
    assert [i["status"] for i in invocations] == ["interrupted", "complete"]
    assert all(i["wall_s"] > 0 for i in invocations)
    assert sum(i["recorded"] for i in invocations) == 18 + len(interrupted)

    report = capbench("report", str(directory), "--format", "json")
    (run,) = json.loads(report.stdout)["runs"]
    assert run["invocations_wall_s"] == [i["wall_s"] for i in invocations]
    assert run["wall_s"] == pytest.approx(sum(run["invocations_wall_s"]))
    terminal = capbench("report", str(directory), env={**os.environ, "COLUMNS": "120"})
    assert "2 invocations:" in terminal.stdout, terminal.stdout


def test_resume_of_a_run_name_names_the_newest_run_and_runs_nothing(tmp_path: Path) -> None:
    home = tmp_path / "results" / "demo"
    for stamp in ("20261221-100000", "20261221-110000"):
        (home / stamp).mkdir(parents=True)
        (home / stamp / rundir.CONFIG_FILE).write_text("name: demo\n")
        rundir.write_manifest(home / stamp, rundir.Manifest(
            name="demo", status="interrupted", planned=1, counts={}, cost_usd=0.0,
            started=f"2026-12-21T{stamp[9:11]}:00:00+00:00", versions={}))
    before = tree_bytes(tmp_path)
    done = capbench("resume", "results/demo", cwd=tmp_path)
    assert done.returncode == 1
    assert "capbench resume results/demo/20261221-110000" in " ".join(done.stderr.split())
    assert tree_bytes(tmp_path) == before
    run = capbench("run", "--resume", cwd=tmp_path)
    assert run.returncode == 1 and "--resume -o DIR" in run.stderr


def test_run_model_api_base_and_strategy_are_the_fields_they_name(tmp_path: Path) -> None:
    demo = REPO / "configs" / "demo.yaml"
    common = ["--dry-run", "--set", "llm.backend=scripted", "--set", "llm.cassette=null"]
    short = capbench("run", str(demo), *common, "--model", "1.5", "--strategy", "cot",
                     "--api-base", "http://127.0.0.1:9/v1")
    long = capbench("run", str(demo), *common, "--set", "llm.model='1.5'", "--set",
                    "strategy.name=cot", "--set", "llm.api_base=http://127.0.0.1:9/v1")
    assert short.returncode == long.returncode == 0, short.stderr + long.stderr
    assert short.stdout == long.stdout and "1.5" in short.stdout
    bad = capbench("run", str(demo), "--strategy", "nope", "--dry-run")
    assert bad.returncode == 2 and "strategy.name" in bad.stderr

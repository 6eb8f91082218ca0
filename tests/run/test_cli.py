"""`capbench run` as a user runs it: subprocesses killed with SIGKILL and SIGINT, resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from capbench.run import runner
from capbench.run.config import load_config
from tests.run.fakes import base_config, resume_hint, write_config

REPO = Path(__file__).resolve().parents[2]
# As the console script starts it: `main` starts a run's first worker before it parses
# the command line and ends the process without tearing the interpreter down.
CLI = [sys.executable, "-c", "from capbench.cli import main; main()"]


def capbench(*args: str, **kwargs) -> subprocess.Popen:
    """Start `capbench ARGS` in its own session (so a signal can reach its whole group)."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    return subprocess.Popen([*CLI, *args], cwd=REPO, env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def lines_in(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def wait_for_lines(path: Path, n: int, process: subprocess.Popen, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while lines_in(path) < n:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, f"fewer than {n} episodes after {timeout_s} s"
        time.sleep(0.05)


def wait_group_gone(pgid: int, timeout_s: float = 30) -> None:
    """Every process of the run (workers included) has exited."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        assert time.monotonic() < deadline, "worker processes outlived the run"
        time.sleep(0.1)


def outcomes(directory: Path) -> dict[str, tuple]:
    """id -> (outcome, sim steps, final poses): equal only if the physics was identical."""
    records = rundir.read_records(directory / rundir.EPISODES_FILE)[0]
    ids = [r.id for r in records]
    assert len(ids) == len(set(ids)), "an episode was recorded twice"
    return {r.id: (r.outcome, r.sim_steps, r.final_state) for r in records}


@pytest.mark.slow
@pytest.mark.timeout(900)  # worker (or Ray) start-up on a loaded machine
def test_sigkill_midway_then_resume_matches_an_uninterrupted_run(tmp_path: Path) -> None:
    raw = base_config(tmp_path, tasks={"episodes_per_cell": 2})
    config_path = write_config(tmp_path / "oracle.yaml", raw)
    reference = load_config(config_path, ["execution.workers=1", f"output.dir={tmp_path / 'ref'}"])
    runner.run(reference, progress=False)
    expected = outcomes(reference.output_dir)
    assert len(expected) == 12
    assert all(outcome == "success" for outcome, _, _ in expected.values())

    killed = tmp_path / "killed"
    process = capbench("run", str(config_path), "--output", str(killed), "--no-progress")
    wait_for_lines(killed / rundir.EPISODES_FILE, 3, process)
    process.send_signal(signal.SIGKILL)  # the runner only: its workers must die with it
    process.wait()
    wait_group_gone(process.pid)
    assert json.loads((killed / rundir.MANIFEST_FILE).read_text())["status"] == "running"
    assert 3 <= len(outcomes(killed)) < 12

    resumed = capbench("run", str(config_path), "--output", str(killed), "--resume",
                       "--no-progress")
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert outcomes(killed) == expected
    manifest = json.loads((killed / rundir.MANIFEST_FILE).read_text())
    assert manifest["status"] == "complete" and manifest["done"] == 12


@pytest.mark.slow
def test_ctrl_c_exits_130_and_keeps_finished_episodes(tmp_path: Path) -> None:
    raw = base_config(tmp_path, tasks={"episodes_per_cell": 3})
    config_path = write_config(tmp_path / "oracle.yaml", raw)
    out_dir = tmp_path / "run"
    process = capbench("run", str(config_path), "--no-progress")
    wait_for_lines(out_dir / rundir.EPISODES_FILE, 2, process)
    os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "interrupted" in err and resume_hint(err) == ["resume", str(out_dir)]
    wait_group_gone(process.pid)
    kept = outcomes(out_dir)
    assert 2 <= len(kept) < 18
    text = (out_dir / rundir.EPISODES_FILE).read_text()
    assert text.endswith("\n")
    assert all(EpisodeRecord.model_validate_json(line) for line in text.splitlines())
    manifest = json.loads((out_dir / rundir.MANIFEST_FILE).read_text())
    assert manifest["status"] == "interrupted" and manifest["done"] == len(kept)
    assert manifest["ended"] is not None


@pytest.mark.slow
def test_demo_config_runs_offline(tmp_path: Path) -> None:
    out_dir = tmp_path / "demo"
    process = capbench("run", "configs/demo.yaml", "--limit", "6", "--output", str(out_dir),
                       "--no-progress")
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert "6/6 episodes" in out
    records = rundir.read_records(out_dir / rundir.EPISODES_FILE)[0]
    assert len({(r.split, r.template) for r in records}) == 6  # every fig2 cell
    assert all(r.outcome not in {"llm_error", "infra_error"} for r in records), [
        r.reason for r in records]
    assert all(r.usage.replayed_calls == r.usage.calls > 0 for r in records)
    assert all(r.model == "scripted" for r in records)


def test_episodes_failing_outside_the_policy_exit_3_and_say_how_to_retry(tmp_path: Path) -> None:
    # Another seed gives other instructions, so the demo cassette misses: llm_error.
    out_dir = tmp_path / "miss"
    process = capbench("run", "configs/demo.yaml", "--set", "tasks.seed=1", "--limit", "1",
                       "--output", str(out_dir), "--no-progress")
    out, err = process.communicate(timeout=300)
    assert process.returncode == 3, err
    assert resume_hint(err) == ["resume", str(out_dir), "--retry-errors"]
    (record,) = rundir.read_records(out_dir / rundir.EPISODES_FILE)[0]
    assert record.outcome == "llm_error" and "replay miss" in record.reason
    assert record.failure_kind == "provider"


def test_a_run_starts_its_first_worker_before_the_command_line_is_parsed() -> None:
    """`capbench run CONFIG` has a worker started ahead (the run takes it); `--help`,
    `--dry-run` and other commands start none; the block ends what no run took."""
    import signal as signals

    from capbench.commands.run import workers_ahead
    from capbench.run.executors import local

    for argv in (["run", "--help"], ["run", "x.yaml", "--dry-run"], ["report", "x"], []):
        with workers_ahead(argv):
            assert not local._AHEAD
    with workers_ahead(["run", "configs/demo.yaml", "-n", "1"]):
        assert len(local._AHEAD) == 1 and len(local._AHEAD_ZYGOTE) == 1
        worker = local._AHEAD[0].process
        zygote = local._AHEAD_ZYGOTE[0]
    assert worker.returncode == -signals.SIGKILL and zygote._process.returncode is not None
    assert not local._AHEAD and not local._AHEAD_ZYGOTE
    for argv, count in ((["run", "c.yaml", "--workers", "3", "-n", "2"], 2),
                        (["run", "c.yaml", "--workers=2"], 2), (["run", "--workers", "x"], 1)):
        with workers_ahead(argv):
            assert len(local._AHEAD) == count, argv
    assert not local._AHEAD


@pytest.mark.slow
def test_a_run_that_exits_at_once_loses_nothing(tmp_path: Path) -> None:
    """`main` ends the process without the interpreter's teardown: every record, the
    manifest's end and the summary on stdout are there."""
    config_path = write_config(tmp_path / "oracle.yaml", base_config(tmp_path))
    process = capbench("run", str(config_path), "-n", "3", "--no-progress")
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert "3/3 episodes" in out and "tables: capbench report" in out
    assert len(outcomes(tmp_path / "run")) == 3
    manifest = json.loads((tmp_path / "run" / rundir.MANIFEST_FILE).read_text())
    assert manifest["status"] == "complete" and manifest["ended"] is not None
    assert manifest["invocations"][-1]["status"] == "complete"

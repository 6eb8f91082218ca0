"""The runner with the local process pool, driven by `FakeRunner` in real worker processes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from capbench.core.errors import RunError
from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from capbench.run import runner
from capbench.run.episode import plan_episodes
from tests.run.fakes import BEHAVIOUR_VAR, FakeRunner, behaviour_env, fake_config, fake_outcome

FIG2_EPISODES = 6  # fig2 has 6 cells; the fake configs run 1 episode per cell


def records_of(directory: Path) -> list[EpisodeRecord]:
    lines = (directory / rundir.EPISODES_FILE).read_text(encoding="utf-8").splitlines()
    return [EpisodeRecord.model_validate_json(line) for line in lines]


def manifest_of(directory: Path) -> dict:
    return json.loads((directory / rundir.MANIFEST_FILE).read_text(encoding="utf-8"))


def test_a_run_writes_records_config_and_manifest(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    summary = runner.run(config, progress=False, factory=FakeRunner)
    records = records_of(summary.directory)
    assert sorted(r.id for r in records) == sorted(ep.id for ep in plan_episodes(config))
    assert all(r.outcome == fake_outcome(r.index) for r in records)
    assert {r.worker for r in records} <= {"local-0", "local-1"}
    manifest = manifest_of(summary.directory)
    assert manifest["status"] == "complete"
    assert manifest["planned"] == manifest["done"] == FIG2_EPISODES
    assert manifest["counts"]["success"] == FIG2_EPISODES  # index 0 everywhere
    assert manifest["isolation"]["process"] is True  # said by a worker once its zygote is up
    assert set(manifest["versions"]) == {"python", "capbench", "pybullet", "litellm"}
    assert manifest["started"] <= manifest["ended"]
    resolved = yaml.safe_load((summary.directory / rundir.CONFIG_FILE).read_text())
    assert resolved == config.resolved()


def test_limit_runs_the_first_k_episodes_of_the_plan(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=2, progress=False, factory=FakeRunner)
    ids = sorted(r.id for r in records_of(config.output_dir))
    assert ids == sorted(ep.id for ep in plan_episodes(config)[:2])
    assert manifest_of(config.output_dir)["planned"] == 2


def test_timeout_kills_the_worker_and_the_pool_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = fake_config(tmp_path, episode_time_limit_s=1.0)
    hung = plan_episodes(config)[0].id
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({hung: "hang"}))
    summary = runner.run(config, progress=False, factory=FakeRunner)
    by_id = {r.id: r for r in records_of(config.output_dir)}
    assert len(by_id) == FIG2_EPISODES
    assert by_id[hung].outcome == "timeout" and not by_id[hung].success
    assert "time limit" in by_id[hung].reason
    assert all(r.outcome == "success" for i, r in by_id.items() if i != hung)
    assert summary.stats.wall_s < 30


def test_a_dead_worker_is_replaced_and_its_episode_is_an_infra_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = fake_config(tmp_path, workers=1)
    plan = plan_episodes(config)
    crashed, broken = plan[1].id, plan[3].id
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({crashed: "crash", broken: "raise"}))
    runner.run(config, progress=False, factory=FakeRunner)
    by_id = {r.id: r for r in records_of(config.output_dir)}
    assert len(by_id) == FIG2_EPISODES
    assert by_id[crashed].outcome == "infra_error"
    assert "died (exit code 3)" in by_id[crashed].reason
    assert by_id[broken].outcome == "infra_error"
    assert "RuntimeError: fake runner bug" in by_id[broken].reason
    # A crash replaces the worker; a runner that raised is rebuilt in the same worker.
    assert len({r.worker for r in by_id.values()}) == 2
    assert manifest_of(config.output_dir)["counts"]["infra_error"] == 2


def test_a_worker_that_cannot_start_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = fake_config(tmp_path)
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({"init": "raise"}))
    with pytest.raises(RunError, match="could not start: RuntimeError: fake start-up failure"):
        runner.run(config, progress=False, factory=FakeRunner)
    manifest = manifest_of(config.output_dir)
    assert manifest["status"] == "failed" and "fake start-up failure" in manifest["error"]


def test_resume_truncates_a_torn_line_and_runs_only_what_is_missing(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=3, progress=False, factory=FakeRunner)
    episodes = config.output_dir / rundir.EPISODES_FILE
    first = records_of(config.output_dir)
    with episodes.open("a", encoding="utf-8") as handle:
        handle.write('{"version": 1, "id": "seen_attri')  # a writer killed mid-line
    with pytest.raises(RunError, match="capbench resume"):
        runner.run(config, progress=False, factory=FakeRunner)
    runner.run(config, resume=True, progress=False, factory=FakeRunner)  # keeps its --limit
    assert len(records_of(config.output_dir)) == 3
    runner.run(config, resume=True, limit=FIG2_EPISODES, progress=False, factory=FakeRunner)
    records = records_of(config.output_dir)
    assert [r.id for r in records[:3]] == [r.id for r in first]
    assert sorted(r.id for r in records) == sorted(ep.id for ep in plan_episodes(config))
    manifest = manifest_of(config.output_dir)
    assert manifest["status"] == "complete" and manifest["done"] == FIG2_EPISODES
    assert len(manifest["resumed"]) == 2


def test_resume_refuses_a_different_config_and_names_the_fields(tmp_path: Path) -> None:
    runner.run(fake_config(tmp_path), limit=1, progress=False, factory=FakeRunner)
    changed = fake_config(tmp_path, episode_time_limit_s=5.0)
    with pytest.raises(RunError) as info:
        runner.run(changed, resume=True, progress=False, factory=FakeRunner)
    assert "execution.episode_time_limit_s: 60.0 -> 5.0" in str(info.value)
    more_workers = fake_config(tmp_path, workers=3)  # execution-only: allowed
    runner.run(more_workers, resume=True, limit=FIG2_EPISODES, progress=False,
               factory=FakeRunner)
    assert len(records_of(more_workers.output_dir)) == FIG2_EPISODES


def test_retry_errors_reruns_only_llm_and_infra_errors_without_duplicates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = fake_config(tmp_path, episode_time_limit_s=1.0)
    plan = plan_episodes(config)
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({plan[0].id: "crash", plan[1].id: "hang"}))
    runner.run(config, progress=False, factory=FakeRunner)
    monkeypatch.delenv(BEHAVIOUR_VAR)
    runner.run(config, resume=True, progress=False, factory=FakeRunner)  # nothing missing
    assert records_of(config.output_dir)[0].outcome in {"infra_error", "timeout"}
    runner.run(config, resume=True, retry_errors=True, progress=False, factory=FakeRunner)
    by_id = {r.id: r for r in records_of(config.output_dir)}
    assert len(records_of(config.output_dir)) == len(by_id) == FIG2_EPISODES
    assert by_id[plan[0].id].outcome == "success"  # the infra_error was retried
    assert by_id[plan[1].id].outcome == "timeout"  # the policy's fault: kept
    assert manifest_of(config.output_dir)["counts"]["infra_error"] == 0


def test_retry_errors_needs_resume(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="only makes sense with --resume"):
        runner.run(fake_config(tmp_path), retry_errors=True, progress=False, factory=FakeRunner)


def test_read_records_rejects_a_corrupt_line_in_the_middle(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=2, progress=False, factory=FakeRunner)
    episodes = config.output_dir / rundir.EPISODES_FILE
    lines = episodes.read_text().splitlines(keepends=True)
    episodes.write_text("garbage\n" + "".join(lines))
    with pytest.raises(RunError, match=r"line 1 of .*episodes.jsonl is not valid JSON"):
        rundir.read_records(episodes)[0]


def test_resume_keeps_a_whole_last_record_that_lost_its_newline(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=2, progress=False, factory=FakeRunner)
    episodes = config.output_dir / rundir.EPISODES_FILE
    episodes.write_bytes(episodes.read_bytes().rstrip(b"\n"))
    assert len(rundir.read_records(episodes)[0]) == 2  # reading never changes the file
    assert not episodes.read_bytes().endswith(b"\n")
    runner.run(config, resume=True, limit=FIG2_EPISODES, progress=False, factory=FakeRunner)
    assert len(records_of(config.output_dir)) == FIG2_EPISODES


def test_records_and_manifest_carry_the_suite_and_physics_versions(tmp_path: Path) -> None:
    from capbench.core.versions import PHYSICS_VERSION, SUITE_VERSION

    summary = runner.run(fake_config(tmp_path), limit=1, progress=False, factory=FakeRunner)
    record = records_of(summary.directory)[0]
    assert (record.suite_version, record.physics_version) == (SUITE_VERSION, PHYSICS_VERSION)
    manifest = manifest_of(summary.directory)
    assert (manifest["suite_version"], manifest["physics_version"]) == (
        SUITE_VERSION, PHYSICS_VERSION)


def test_resume_refuses_episodes_of_another_suite_or_physics_version(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=1, progress=False, factory=FakeRunner)
    episodes = config.output_dir / rundir.EPISODES_FILE
    old = json.loads(episodes.read_text())
    for field in ("suite_version", "physics_version"):
        del old[field]
    old["version"] = 2  # as a capbench before the versions wrote it
    episodes.write_text(json.dumps(old) + "\n")
    assert records_of(config.output_dir)[0].suite_version == 1
    with pytest.raises(RunError, match="suite version 1 and physics version 1"):
        runner.run(config, resume=True, progress=False, factory=FakeRunner)


def test_workers_started_ahead_serve_the_run_and_the_rest_end(tmp_path: Path) -> None:
    """`capbench run` starts workers before it reads the config: the run's executor takes
    those it needs (the one it took ran the episodes and stopped when told: exit 0) and
    kills the others at once; a block that ran nothing kills its own."""
    import signal

    from capbench.run.executors import local

    config = fake_config(tmp_path, workers=1)
    with local.started_ahead(2):
        ahead = [launched.process for launched in local._AHEAD]
        summary = runner.run(config, progress=False, factory=FakeRunner)
        assert not local._AHEAD
    assert summary.manifest.status == "complete" and summary.manifest.done == FIG2_EPISODES
    assert [process.returncode for process in ahead] == [0, -signal.SIGKILL]
    with local.started_ahead(1):
        unused = local._AHEAD[0].process
    assert unused.returncode == -signal.SIGKILL and not local._AHEAD


def test_what_starts_a_worker_imports_nothing_heavy() -> None:
    """`capbench run` imports the CLI and the local executor to start its first worker
    before it reads the config, and a worker imports its module before it starts its
    zygote: none may pull in pydantic, numpy, pybullet, yaml, pygments or the tasks (that
    was half a second of a worker's start-up before its zygote could start)."""
    import subprocess
    import sys

    from capbench.core.interpreter import child_path

    heavy = ["pydantic", "numpy", "pybullet", "yaml", "pygments", "capbench.tasks",
             "capbench.run.episode", "capbench.llm.base"]
    probe = (f"import sys; sys.path[:] = {child_path()!r}\n"
             "import capbench.cli, capbench.run.executors.local, capbench.run.executors.worker\n"
             f"print([m for m in {heavy!r} if m in sys.modules])")
    shown = subprocess.run([sys.executable, "-S", "-c", probe], capture_output=True,
                           text=True, check=True, timeout=120)
    assert shown.stdout.strip() == "[]", shown.stdout + shown.stderr


def test_the_workers_of_a_run_share_one_zygote_which_the_runner_reaps(tmp_path: Path) -> None:
    """Two workers fork their code processes from one zygote, a child of the runner (this
    process), which is gone once the run has returned: reaped, so its CPU is counted."""
    import os

    from tests.run.fakes import ZygoteRunner

    config = fake_config(tmp_path, workers=2)
    runner.run(config, progress=False, factory=ZygoteRunner)
    seen = [json.loads(r.reason) for r in records_of(config.output_dir)]
    assert len(seen) == FIG2_EPISODES and all(s["x"] == 42 for s in seen)
    assert len({s["worker"] for s in seen}) == 2  # both workers ran episodes
    assert len({s["zygote"] for s in seen}) == 1
    assert seen[0]["zygote_parent"] == os.getpid()
    assert not Path(f"/proc/{seen[0]['zygote']}").exists()


def test_a_worker_whose_shared_zygote_died_forks_from_one_of_its_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run's zygote is killed after the first episode: the next episodes of the
    worker still run their code (no infra_error), from a zygote the worker started."""
    import os

    from tests.run.fakes import ZygoteRunner

    config = fake_config(tmp_path, workers=1)
    first = plan_episodes(config)[0].id
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({first: "kill_zygote"}))
    runner.run(config, limit=3, progress=False, factory=ZygoteRunner)
    records = records_of(config.output_dir)
    assert [r.outcome for r in records] == ["success"] * 3  # index 0 of three cells
    seen = [json.loads(r.reason) for r in records]
    assert all(s["x"] == 42 for s in seen)
    assert seen[0]["zygote_parent"] == os.getpid()
    assert seen[1]["zygote"] == seen[2]["zygote"] != seen[0]["zygote"]
    assert seen[1]["zygote_parent"] == seen[1]["worker"]


def test_the_runner_and_a_worker_before_its_first_episode_import_no_shapely() -> None:
    """Only the zygote and its code processes run shapely; the runner and a worker read
    model code knowing only shapely's names (`check.SHAPELY_GLOBALS`): importing it was
    20-30 ms of each one's start-up."""
    import subprocess
    import sys

    from capbench.core.interpreter import child_path

    probe = (f"import sys; sys.path[:] = {child_path()!r}\n"
             "import capbench.cli, capbench.run.runner, capbench.policy.registry, "
             "capbench.run.episode, capbench.run.resolve, capbench.sim\n"
             "from capbench.isolation.check import PROVIDED_NAMES\n"
             "print('shapely' in sys.modules, 'LineString' in PROVIDED_NAMES)")
    shown = subprocess.run([sys.executable, "-S", "-c", probe], capture_output=True,
                           text=True, check=True, timeout=120)
    assert shown.stdout.split() == ["False", "True"], shown.stdout + shown.stderr

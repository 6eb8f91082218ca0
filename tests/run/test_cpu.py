"""The run's whole-tree CPU figure counts what its code processes spent, and workers import
the capbench the runner imported whatever the current directory holds."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from capbench.bench.run import tree_cpu_s
from capbench.results import rundir
from capbench.run import runner
from capbench.run.config import parse_config
from tests.run.fakes import BURN_LOOPS_VAR, BURN_PROGRAM, BurnRunner, base_config, write_config

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def _burn_loops(target_s: float) -> tuple[int, float]:
    """A loop count that takes about `target_s` of CPU here, and what it took."""
    loops = 200_000
    while True:
        started = time.process_time()
        exec(BURN_PROGRAM.format(loops=loops), {})  # noqa: S102 (our own constant program)
        spent = time.process_time() - started
        if spent >= target_s / 4:
            loops = int(loops * target_s / spent)
            started = time.process_time()
            exec(BURN_PROGRAM.format(loops=loops), {})  # noqa: S102
            return loops, time.process_time() - started
        loops *= 4


@pytest.mark.timeout(600)
def test_a_code_process_burning_cpu_shows_in_the_runs_whole_tree_cpu(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two episodes whose code processes burn about 1 s each against the same run with
    an empty loop. Without the zygote reaping its children, the kernel reaps them and
    their CPU reaches no one's usage: the two runs then differ by about nothing. The burn
    is long so that the few tenths a run's own start-up varies by on a loaded machine
    (CI once saw an idle run cost 0.17 s more than its burning twin) cannot hide it."""
    loops, burn_s = _burn_loops(1.0)
    spent = {}
    for label, count in (("idle", 0), ("burn", loops)):
        monkeypatch.setenv(BURN_LOOPS_VAR, str(count))
        config = parse_config(base_config(tmp_path / label, execution={"workers": 1}))
        before = tree_cpu_s()
        runner.run(config, limit=2, progress=False, factory=BurnRunner)
        spent[label] = tree_cpu_s() - before
        records = rundir.read_records(config.output_dir / rundir.EPISODES_FILE)[0]
        assert [r.reason for r in records] == ["completed", "completed"]
    extra = spent["burn"] - spent["idle"]
    assert extra > 2 * burn_s * 0.6, (spent, burn_s)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_workers_import_the_runners_capbench_not_one_in_the_current_directory(
    tmp_path: Path
) -> None:
    """A folder with a decoy `capbench/` (its import writes a mark and fails): a run
    started there, with PYTHONPATH naming the real one, never imports the decoy. Before,
    workers started as `python -m capbench.run.executors.worker` and imported it first."""
    mark = tmp_path / "decoy_imported"
    decoy = tmp_path / "here" / "capbench"
    (decoy / "executors").mkdir(parents=True)
    (decoy / "policy").mkdir()
    loud = (f"open({str(mark)!r}, 'a').write(__name__ + '\\n')\n"
            "raise ImportError('the decoy capbench was imported')\n")
    for package in (decoy, decoy / "executors", decoy / "policy"):
        (package / "__init__.py").write_text(loud)
    config = write_config(tmp_path / "run.yaml", base_config(tmp_path, execution={"workers": 1}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    # The CLI itself as an installed console script would start it: not from the folder.
    command = [sys.executable, "-c",
               f"import sys; sys.path[0] = {str(REPO)!r}; from capbench.cli import app; "
               "app(prog_name='capbench')",
               "run", str(config), "-n", "1", "--no-progress"]
    done = subprocess.run(command, cwd=decoy.parent, env=env, capture_output=True, text=True,
                          timeout=500)
    assert done.returncode == 0, done.stdout + done.stderr
    assert not mark.exists(), mark.read_text()
    records = rundir.read_records(tmp_path / "run" / rundir.EPISODES_FILE)[0]
    assert [r.outcome for r in records] == ["success"]

"""Timed runs for `capbench bench run`: episodes per second once every worker was up, and
the CPU of the whole process tree per episode.

The tree's CPU is this process's own plus every descendant it has reaped
(`tree_cpu_s`): the runner reaps its workers, each worker its zygote, each zygote its code
processes (`capbench.isolation.zygote`), so nothing a run started is missed once it ended.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from capbench.run.config import RunConfig, parse_config
from capbench.run.runner import run


@dataclass(frozen=True)
class Throughput:
    """One timed run: episodes per second once every worker was up (start-up excluded).

    `cpu_s` (CPU seconds of the whole tree: the runner, its workers, their zygotes and
    code processes) over `wall_s` says how many cores the run really got: on a shared
    machine, fewer than `workers` means the CPU, not the runner, capped the speed-up.
    `load_avg` is the 1-minute load average when the run started.
    """

    workers: int
    episodes: int
    successes: int
    wall_s: float
    startup_s: float
    cpu_s: float
    load_avg: float

    @property
    def episodes_per_s(self) -> float:
        return self.episodes / max(self.wall_s - self.startup_s, 1e-9)

    @property
    def cores_used(self) -> float:
        return self.cpu_s / max(self.wall_s, 1e-9)

    @property
    def cpu_per_episode_s(self) -> float:
        return self.cpu_s / max(self.episodes, 1)


def tree_cpu_s() -> float:
    """CPU seconds of this process and of every descendant it has reaped, so far."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def measure_throughput(config: RunConfig, workers: int, directory: Path) -> Throughput:
    """Run `config` with `workers` workers into `directory` (which must be new) and time it."""
    raw = config.model_dump(mode="json")
    raw["execution"]["workers"] = workers
    raw["output"]["dir"] = str(directory)
    load_avg = os.getloadavg()[0]
    before = tree_cpu_s()  # the workers count once reaped, at the end of the run
    summary = run(parse_config(raw), progress=False)
    cpu_s = tree_cpu_s() - before
    return Throughput(
        workers=workers,
        episodes=summary.manifest.done,
        successes=summary.manifest.counts["success"],
        wall_s=summary.stats.wall_s,
        startup_s=summary.stats.ready_s,
        cpu_s=cpu_s,
        load_avg=load_avg,
    )


@dataclass(frozen=True)
class WholeRun:
    """One `capbench run` as a user starts it (a new Python): wall and CPU seconds of the
    whole process tree, start-up and exit included."""

    label: str
    wall_s: float
    cpu_s: float


def time_whole_run(label: str, config: Path, directory: Path, *args: str,
                   baseline: Path | None = None) -> WholeRun:
    """Run `capbench run CONFIG --output DIRECTORY ARGS...` in a new process and time it:
    this capbench, or the checkout `baseline` (another commit's capbench, started from its
    own folder with only it on `PYTHONPATH`, so its workers import it too)."""
    import subprocess
    import sys
    import time

    from capbench.core.interpreter import module_command

    run_args = ("run", str(config), "--output", str(directory), "--no-progress", *args)
    if baseline is None:
        command, env, cwd = module_command("capbench", *run_args), None, None
    else:
        command = [sys.executable, "-m", "capbench", *run_args]
        env, cwd = {**os.environ, "PYTHONPATH": str(baseline)}, baseline
    before = os.times()
    started = time.monotonic()
    done = subprocess.run(command, capture_output=True, text=True, check=False, env=env,
                          cwd=cwd)
    wall = time.monotonic() - started
    after = os.times()
    if done.returncode != 0:
        raise RuntimeError(f"{label}: capbench run exited {done.returncode}: "
                           f"{done.stderr.strip()[-500:]}")
    cpu = ((after.children_user + after.children_system)
           - (before.children_user + before.children_system))
    return WholeRun(label=label, wall_s=wall, cpu_s=cpu)


@dataclass(frozen=True)
class StartupBench:
    """`capbench bench startup`: every round of each whole run, and the load around them."""

    runs: dict[str, list[WholeRun]]
    load_before: float
    load_after: float


ONE_EPISODE = "oracle table6, 1 episode, 1 worker"
ONE_WORKER = "oracle table6, 24 episodes, 1 worker"
TWO_WORKERS = "oracle table6, 24 episodes, 2 workers"
DEMO = "replayed demo (30 multi-agent episodes, 2 workers)"


def baseline_label(label: str) -> str:
    """The label of the baseline checkout's run of `label`."""
    return f"{label}, the baseline checkout"


BASELINE_DEMO = baseline_label(DEMO)

# The whole runs `bench startup` times: label -> (shipped config, extra arguments).
STARTUP_RUNS: dict[str, tuple[str, tuple[str, ...]]] = {
    ONE_EPISODE: ("oracle_table6.yaml", ("-n", "1", "--workers", "1")),
    ONE_WORKER: ("oracle_table6.yaml", ("-n", "24", "--workers", "1")),
    TWO_WORKERS: ("oracle_table6.yaml", ("-n", "24", "--workers", "2")),
    DEMO: ("demo.yaml", ()),
}


def measure_startup(rounds: int, directory: Path, baseline: Path | None = None
                    ) -> StartupBench:
    """`rounds` rounds of every run of `STARTUP_RUNS`, interleaved (one of each per round),
    so a change in the machine's load spreads over all of them alike. With `baseline`,
    each run of that checkout (its own configs) right beside this one's, the two in turn
    first, so each round gives a before/after ratio of every run."""
    from capbench.core.data import data_dir

    configs = data_dir("configs")
    load_before = os.getloadavg()[0]
    runs: dict[str, list[WholeRun]] = {}
    for round_ in range(rounds):
        for i, (label, (name, args)) in enumerate(STARTUP_RUNS.items()):
            pair: list[tuple[str, Path | None]] = [(label, None)]
            if baseline is not None:
                pair.append((baseline_label(label), baseline))
            for j, (shown, checkout) in enumerate(pair if round_ % 2 == 0 else pair[::-1]):
                out = directory / f"r{round_}-{i}-{j}"
                config = (configs if checkout is None else checkout / "configs") / name
                runs.setdefault(shown, []).append(
                    time_whole_run(shown, config, out, *args, baseline=checkout))
    return StartupBench(runs=runs, load_before=load_before, load_after=os.getloadavg()[0])

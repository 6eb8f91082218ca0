"""Timed runs for `capbench bench run`: episodes per second once every worker was up, and
the CPU of the whole process tree per episode.

The tree's CPU is this process's own plus every descendant it has reaped
(`tree_cpu_s`): the runner reaps its workers, each worker its zygote, each zygote its code
processes (`capbench.policy.zygote`), so nothing a run started is missed once it ended.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from capbench.config import RunConfig, parse_config
from capbench.runner import run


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

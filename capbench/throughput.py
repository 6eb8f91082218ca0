"""Timed runs for `capbench bench run`: episodes per second once every worker was up."""

from __future__ import annotations

import os
import resource
from dataclasses import dataclass
from pathlib import Path

from capbench.config import RunConfig, parse_config
from capbench.runner import run


@dataclass(frozen=True)
class Throughput:
    """One timed run: episodes per second once every worker was up (start-up excluded).

    `worker_cpu_s` (CPU seconds of all workers) over `wall_s` says how many cores the run
    really got: on a shared machine, fewer than `workers` means the CPU, not the runner,
    capped the speed-up. `load_avg` is the 1-minute load average when the run started.
    """

    workers: int
    episodes: int
    successes: int
    wall_s: float
    startup_s: float
    worker_cpu_s: float
    load_avg: float

    @property
    def episodes_per_s(self) -> float:
        return self.episodes / max(self.wall_s - self.startup_s, 1e-9)

    @property
    def cores_used(self) -> float:
        return self.worker_cpu_s / max(self.wall_s, 1e-9)


def measure_throughput(config: RunConfig, workers: int, directory: Path) -> Throughput:
    """Run `config` with `workers` workers into `directory` (which must be new) and time it."""
    raw = config.model_dump(mode="json")
    raw["execution"]["workers"] = workers
    raw["output"]["dir"] = str(directory)
    load_avg = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)  # workers count once joined
    summary = run(parse_config(raw), progress=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return Throughput(
        workers=workers,
        episodes=summary.manifest.done,
        successes=summary.manifest.counts["success"],
        wall_s=summary.stats.wall_s,
        startup_s=summary.stats.ready_s,
        worker_cpu_s=(after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        load_avg=load_avg,
    )

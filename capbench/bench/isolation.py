"""Measured cost of isolation: what a code process adds to one episode.

`capbench bench run` prints it. An episode pays for one fork from the warm zygote and its
confinement, a message round trip per robot-API call and the kill at the end; the
baseline is the same program run by the in-process friendly layer alone
(`check.execute`), which is what an episode cost before code processes existed.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from capbench.isolation import check
from capbench.isolation.code_process import CodeProcess
from capbench.isolation.zygote import zygote, zygote_running

# A real episode runs for a second or more (physics, model calls), time the zygote uses
# to fork and confine the next episode's process; the benchmark leaves it that long.
BETWEEN_EPISODES_S = 0.2
# An oracle-sized program: a few look-ups and two actions.
PROGRAM = """
names = get_obj_names()
points = [get_obj_pos(name) for name in names]
centre = np.mean(points, axis=0)
put_first_on_second(names[0], names[1])
put_first_on_second(names[2], centre)
"""


@dataclass(frozen=True)
class IsolationBenchmark:
    episodes: int
    zygote_start_s: float | None  # once per worker; None: it was already running
    median_start_ms: float  # fork, confine, first message
    median_isolated_ms: float  # start + the program + close
    median_in_process_ms: float  # the program under the in-process layer only
    layers: dict[str, Any]
    load_avg: float  # 1-minute load average at the start: wake-ups wait on a busy machine

    @property
    def median_overhead_ms(self) -> float:
        return self.median_isolated_ms - self.median_in_process_ms


def _functions() -> dict[str, Any]:
    positions = {"red block": np.array([0.1, -0.5]), "blue block": np.array([-0.1, -0.4]),
                 "green bowl": np.array([0.0, -0.6])}
    return {"get_obj_names": lambda: list(positions),
            "get_obj_pos": lambda name: positions[name].copy(),
            "put_first_on_second": lambda obj, target: None}


def measure(episodes: int = 30) -> IsolationBenchmark:
    """Time `episodes` code processes running `PROGRAM`, and the in-process baseline."""
    load_avg = os.getloadavg()[0]
    fresh = not zygote_running()
    started = time.perf_counter()
    zygote()
    zygote_s = time.perf_counter() - started if fresh else None
    functions = _functions()
    starts, isolated, in_process = [], [], []
    layers: dict[str, Any] = {}
    for _ in range(episodes):
        time.sleep(BETWEEN_EPISODES_S)
        t0 = time.perf_counter()
        process = CodeProcess(functions, budget_s=20.0)
        t1 = time.perf_counter()
        result = process.run(PROGRAM, names=functions)
        process.close()
        t2 = time.perf_counter()
        if result.status != "completed":
            raise RuntimeError(f"the benchmark program failed: {result.error}")
        layers = process.layers
        baseline = check.execute(PROGRAM, {**functions, "np": np})
        t3 = time.perf_counter()
        if baseline.status != "completed":
            raise RuntimeError(f"the benchmark program failed in-process: {baseline.error}")
        starts.append(t1 - t0)
        isolated.append(t2 - t0)
        in_process.append(t3 - t2)
    return IsolationBenchmark(
        episodes=episodes, zygote_start_s=zygote_s,
        median_start_ms=1e3 * statistics.median(starts),
        median_isolated_ms=1e3 * statistics.median(isolated),
        median_in_process_ms=1e3 * statistics.median(in_process), layers=layers,
        load_avg=load_avg,
    )

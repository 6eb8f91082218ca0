"""What camera perception costs per episode: what `capbench bench perception` prints.

The oracle runs the same table6 episodes under ground truth and under camera perception,
alternating one episode of each, in this process: the CPU time of this process per
episode (physics, the robot API, rendering and detection; the code process's own CPU is
the same program in both) and the ratio of the two, so that a busy machine slows both
alike (docs/perception.md).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

from capbench.core.scene import Perception
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeRunner, plan_episodes


@dataclass(frozen=True)
class PerceptionBenchmark:
    episodes: int  # per perception
    ground_truth_cpu_s: float  # mean CPU s per episode
    camera_cpu_s: float
    ratio: float  # camera over ground truth, of the summed CPU
    frames_per_episode: float  # top views the camera rendered and read, mean
    queries_per_episode: float  # times the API asked what it sees (a view each, uncached)
    cpu_s_per_frame: float  # rendering and detecting one view
    successes: dict[str, int]


def measure(episodes_per_cell: int) -> PerceptionBenchmark:
    """Alternate the oracle's episodes under both perceptions and time them."""
    configs = {p: _config(p, episodes_per_cell) for p in ("ground_truth", "camera")}
    episodes = plan_episodes(configs["camera"])
    runners = {p: EpisodeRunner(c, worker=f"bench-{p}") for p, c in configs.items()}
    cpu: dict[str, list[float]] = {p: [] for p in runners}
    successes = dict.fromkeys(runners, 0)
    frames: list[int] = []
    queries: list[int] = []
    seen_cpu: list[float] = []
    try:
        for episode in episodes:
            for perception, runner in runners.items():
                start = time.process_time()
                record = runner.run(episode)
                cpu[perception].append(time.process_time() - start)
                successes[perception] += record.success
                if record.perception is not None:
                    frames.append(record.perception.frames)
                    queries.append(record.perception.queries)
                    seen_cpu.append(record.perception.cpu_s)
    finally:
        for runner in runners.values():
            runner.close()
    return PerceptionBenchmark(
        episodes=len(episodes), ground_truth_cpu_s=statistics.mean(cpu["ground_truth"]),
        camera_cpu_s=statistics.mean(cpu["camera"]),
        ratio=sum(cpu["camera"]) / sum(cpu["ground_truth"]),
        frames_per_episode=statistics.mean(frames), queries_per_episode=statistics.mean(queries),
        cpu_s_per_frame=sum(seen_cpu) / max(sum(frames), 1), successes=successes,
    )


def _config(perception: Perception, episodes_per_cell: int) -> RunConfig:
    return parse_config({
        "name": f"bench-perception-{perception}", "strategy": {"name": "oracle"},
        "perception": perception,
        "tasks": {"suite": "table6", "episodes_per_cell": episodes_per_cell, "seed": 0},
    }, source="capbench bench perception")

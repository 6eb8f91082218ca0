"""`capbench bench llm`: how a latency-bound run scales with episodes in flight.

A local fake provider (`capbench.bench.fake_provider`, its own process, 127.0.0.1) answers
every call after a set latency. For each backend asked for (`litellm`, `openai`: the
gateway's two clients of an OpenAI-compatible server) and each in-flight level, `cot`
episodes (one call each, no robot action) run through the real runner, gateway and that
backend. The openai runs come first: they run in this process, and once the litellm runs
have imported litellm (seconds of CPU, hundreds of MB) every later run would carry it.
Figures:

- steady-state episodes/s: episodes finished after the first `in_flight` of them, over the
  time they took (start-up and the first wave excluded), beside the ideal in-flight ÷
  latency;
- the time from the start of the run to its first finished episode;
- peak resident memory of all capbench processes together (the runner and its workers;
  not the fake provider), sampled every 0.25 s from /proc;
- CPU seconds per episode of the whole tree (the runner, its workers, their zygotes and
  code processes; `capbench.bench.run.tree_cpu_s`, not the fake provider, which is reaped
  after every run): with C cores, C ÷ that is the ceiling the CPU puts on episodes/s,
  whatever the latency;
- the time the fake provider takes to answer one call, measured before the runs: the
  ideal holds only if that is the set latency.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from capbench.bench.run import tree_cpu_s
from capbench.core.interpreter import module_command
from capbench.run.config import parse_config
from capbench.run.runner import run

_SAMPLE_S = 0.25
_PAGE = os.sysconf("SC_PAGE_SIZE")


# The backends `bench` can measure, in the order it measures them (see the docstring).
BACKENDS = ("openai", "litellm")


@dataclass(frozen=True)
class LLMBench:
    backend: str
    in_flight: int
    workers: int
    episodes: int
    latency_s: float
    steady_per_s: float
    first_s: float
    wall_s: float
    peak_rss_bytes: int
    cpu_s: float

    @property
    def ideal_per_s(self) -> float:
        return self.in_flight / self.latency_s

    @property
    def cpu_per_episode_s(self) -> float:
        return self.cpu_s / max(self.episodes, 1)


@dataclass(frozen=True)
class LLMBenchRun:
    """Every measured level, and how long the fake provider itself took to answer (the
    median of a few calls before the runs): the ideal assumes it adds nothing."""

    provider_s: float
    results: list[LLMBench]


def provider_answer_s(api_base: str, calls: int = 3) -> float:
    """The median time of `calls` sequential chat completions on one kept-alive connection."""
    import httpx

    body = {"model": "bench-probe", "messages": [{"role": "user", "content": "x" * 2000}]}
    times = []
    with httpx.Client() as client:
        client.get(f"{api_base}/models")  # the connection is made outside the timed calls
        for _ in range(calls):
            started = time.monotonic()
            client.post(f"{api_base}/chat/completions", json=body).raise_for_status()
            times.append(time.monotonic() - started)
    return statistics.median(times)


@contextlib.contextmanager
def fake_provider(latency_s: float) -> Iterator[str]:
    """Start the fake provider; yields its api_base. Always stopped on the way out."""
    process = subprocess.Popen(module_command("capbench.bench.fake_provider", str(latency_s)),
                               stdout=subprocess.PIPE, text=True)
    try:
        assert process.stdout is not None
        port = int(process.stdout.readline())
        yield f"http://127.0.0.1:{port}/v1"
    finally:
        process.kill()
        process.wait()


def _tree(root: int, skip: int) -> list[int]:
    """`root` and its descendants, without `skip` and its own."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                stat = Path(f"/proc/{entry}/stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry))
    found, todo = [], [root]
    while todo:
        pid = todo.pop()
        if pid == skip:
            continue
        found.append(pid)
        todo.extend(children.get(pid, []))
    return found


def _rss(pids: list[int]) -> int:
    rss = 0
    for pid in pids:
        with contextlib.suppress(OSError, IndexError, ValueError):
            rss += int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * _PAGE
    return rss


class _Watch:
    """Samples finished episodes (lines of episodes.jsonl) and the tree's memory."""

    def __init__(self, episodes: Path, skip_pid: int) -> None:
        self.episodes = episodes
        self.skip_pid = skip_pid
        self.times: list[float] = []
        self.peak_rss = 0
        self.own_cpu_s = 0.0  # the watch's own CPU, not the run's
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        last_sample, offset = 0.0, 0
        while not self._stop.wait(0.01):
            now = time.monotonic()
            with contextlib.suppress(OSError), self.episodes.open("rb") as handle:
                handle.seek(offset)
                new = handle.read()
                offset += len(new)
                self.times.extend([now] * new.count(b"\n"))
            if now - last_sample >= _SAMPLE_S:
                last_sample = now
                self.peak_rss = max(self.peak_rss, _rss(_tree(os.getpid(), self.skip_pid)))
        self.own_cpu_s = time.thread_time()

    def __enter__(self) -> _Watch:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()


def measure(api_base: str, provider_pid: int, backend: str, in_flight: int, workers: int,
            latency_s: float, directory: Path, waves: int) -> LLMBench:
    """One run of `waves * in_flight` one-call episodes (at least 8) at `in_flight`."""
    episodes = max(8, waves * in_flight)
    config = parse_config({
        "name": f"bench_llm_{backend}_{in_flight}",
        "strategy": {"name": "cot"},
        "llm": {"backend": backend, "model": "openai/bench-fake", "api_base": api_base,
                "prices": {"openai/bench-fake": {"prompt": 0.0, "completion": 0.0}}},
        "tasks": {"suite": "table6", "episodes_per_cell": -(-episodes // 22)},
        "execution": {"workers": workers, "in_flight": in_flight},
        "output": {"dir": str(directory)},
    })
    from capbench.results import rundir

    start = time.monotonic()
    cpu_before = tree_cpu_s()
    with _Watch(directory / rundir.EPISODES_FILE, provider_pid) as watch:
        summary = run(config, limit=episodes, progress=False)
    cpu_s = tree_cpu_s() - cpu_before - watch.own_cpu_s
    times = watch.times
    wave_end = times[min(in_flight, len(times)) - 1]
    later = len(times) - min(in_flight, len(times))
    steady = later / max(times[-1] - wave_end, 1e-9) if later else 0.0
    return LLMBench(
        backend=backend, in_flight=in_flight, workers=workers, episodes=summary.manifest.done,
        latency_s=latency_s, steady_per_s=steady, first_s=times[0] - start,
        wall_s=time.monotonic() - start, peak_rss_bytes=watch.peak_rss,
        cpu_s=cpu_s,
    )


def bench(levels: list[int], workers: int, latency_s: float,
          backends: tuple[str, ...], waves: int) -> LLMBenchRun:
    """Every level for every backend of `backends`, in the order of `BACKENDS`."""
    results = []
    with fake_provider(latency_s) as api_base, \
            tempfile.TemporaryDirectory(prefix="capbench-bench-llm-") as tmp:
        provider_s = provider_answer_s(api_base)
        provider_pid = _provider_pid()
        for backend in (b for b in BACKENDS if b in backends):
            for level in levels:
                results.append(measure(api_base, provider_pid, backend, level, workers,
                                       latency_s, Path(tmp) / f"{backend}{level}", waves))
    return LLMBenchRun(provider_s=provider_s, results=results)


def _provider_pid() -> int:
    """The fake provider: this process's child running capbench.bench.fake_provider."""
    for pid in _tree(os.getpid(), -1):
        with contextlib.suppress(OSError):
            if b"capbench.bench.fake_provider" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return pid
    return -1

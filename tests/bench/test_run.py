"""`capbench bench run` (oracle episodes, 1 and 2 workers) and `capbench bench llm`
(one-call episodes against the fake provider), and the fake provider's own latency."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.bench.llm import fake_provider, provider_answer_s
from capbench.cli import app


@pytest.mark.slow
@pytest.mark.timeout(900)  # worker (or Ray) start-up on a loaded machine
def test_bench_run_prints_episodes_per_second_for_1_and_2_workers() -> None:
    result = CliRunner().invoke(app, ["bench", "run", "--episodes-per-cell", "1"],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    rows = re.findall(r"│\s+([12])\s+│\s+22\s+│\s+22\s+│", result.output)
    assert rows == ["1", "2"], result.output  # 22 episodes, all successes, per worker count
    assert re.search(r"2 workers / 1 worker: \d+\.\d\dx", result.output)


def test_the_fake_provider_answers_after_its_latency_not_later() -> None:
    """The bench's ideal is in flight / latency, so the provider must add nothing of its
    own. With Nagle's algorithm on its sockets, every answer on a kept-alive connection
    waited about 40 ms more for the client's delayed ACK."""
    latency = 0.05
    with fake_provider(latency) as api_base:
        extra = provider_answer_s(api_base, calls=9) - latency
    assert extra < 0.025, f"the fake provider took {extra * 1000:.0f} ms beyond its latency"


@pytest.mark.timeout(600)
def test_bench_llm_prints_throughput_against_the_ideal() -> None:
    result = CliRunner().invoke(
        app, ["bench", "llm", "--latency", "0.2", "--in-flight", "4", "--waves", "3",
              "--backend", "openai"],
        env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    row = re.search(r"│\s+4\s+│\s+(\d+)\s+│\s+([\d.]+)\s+│\s+20\.00\s+│\s+([\d.]+)\s+│",
                    result.output)
    assert row, result.output  # in flight 4 at 0.2 s: an ideal of 20 episodes/s
    episodes, per_s, ratio = int(row[1]), float(row[2]), float(row[3])
    assert episodes == 12 and per_s > 0 and ratio == pytest.approx(per_s / 20, abs=0.01)
    assert "litellm backend" not in result.output
    answered = re.search(r"answered a call in ([\d.]+) s", result.output)
    assert answered and 0.2 <= float(answered[1]) < 0.225, result.output


@pytest.mark.slow
@pytest.mark.timeout(900)  # four whole runs on a loaded machine
def test_bench_startup_prints_whole_runs_and_the_two_worker_ratio() -> None:
    """Each figure on its own line; `--baseline` (here this very checkout) runs each run
    of that checkout beside this one's and prints the ratios of each."""
    baseline = Path(__file__).resolve().parents[2]
    result = CliRunner().invoke(app, ["bench", "startup", "--rounds", "1",
                                      "--baseline", str(baseline)],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for label in ("oracle table6, 1 episode, 1 worker", "24 episodes, 1 worker",
                  "24 episodes, 2 workers", "replayed demo (30", "the baseline checkout"):
        row = re.search(re.escape(label) + r"[^│]*│\s+([\d.]+)\s+│\s+([\d.]+)\s+│",
                        result.output)
        assert row and float(row[1]) > 0 and float(row[2]) > 0, (label, result.output)
    assert re.search(r"one oracle episode, whole run \(wall\): \d+\.\d\d s", result.output)
    assert re.search(r"1 worker / 2 workers \(wall\): \d+\.\d\dx", result.output)
    assert re.search(r"replayed demo, CPU this / .*: \d+\.\d\dx \(median", result.output)
    for label in ("1 episode, 1 worker", "24 episodes, 1 worker", "24 episodes, 2 workers",
                  "replayed demo (30"):
        assert re.search(re.escape(label) + r".*, this / .*: wall \d+\.\d\dx, CPU "
                         r"\d+\.\d\dx", result.output), (label, result.output)
    assert re.search(r"1 worker / 2 workers \(wall\), .*: \d+\.\d\dx", result.output)
    assert re.search(r"Load \(1-min average\) [\d.]+ before", result.output)

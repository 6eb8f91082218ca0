"""`capbench bench run`: throughput of the runner on oracle episodes, 1 and 2 workers."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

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

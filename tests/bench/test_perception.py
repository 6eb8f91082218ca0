"""`capbench bench perception`: the same oracle episodes under both perceptions, timed."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from capbench.cli import app


@pytest.mark.slow
def test_the_bench_times_both_perceptions_on_the_same_episodes() -> None:
    result = CliRunner().invoke(app, ["bench", "perception", "--episodes-per-cell", "1",
                                      "--format", "json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert figures["episodes"] == 22
    assert figures["successes"] == {"ground_truth": 22, "camera": 22}
    assert figures["ground_truth_cpu_s"] > 0 and figures["camera_cpu_s"] > 0
    assert 1 <= figures["frames_per_episode"] <= figures["queries_per_episode"]
    assert 0 < figures["cpu_s_per_frame"] < 1

"""The report on directories written by the real runner, not by our synthetic writer."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from tests.report.synth import direct_counts

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "ci.yaml"


def _run(output: Path, strategy: str, limit: int | None = None) -> None:
    command = [sys.executable, "-c", "from capbench.cli import app; app()", "run", str(CONFIG),
               "--output", str(output), "--workers", "1", "--no-progress",
               "--set", f"name=report_{strategy}", "--set", f"strategy.name={strategy}",
               "--set", "tasks.suite=fig2", "--set", "tasks.episodes_per_cell=1"]
    if limit is not None:
        command += ["--limit", str(limit)]
    subprocess.run(command, check=True, capture_output=True, timeout=600)


@pytest.mark.slow
@pytest.mark.skipif(not CONFIG.is_file(), reason="configs/ci.yaml is not in this checkout")
def test_report_on_runner_output(tmp_path: Path) -> None:
    cap, cot = tmp_path / "cap", tmp_path / "cot"
    _run(cap, "cap")
    _run(cot, "cot", limit=3)
    result = CliRunner().invoke(app, ["report", str(cap), str(cot), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for run_dir, run in zip((cap, cot), data["runs"], strict=True):
        truth = direct_counts(run_dir)
        for cell in run["cells"]:
            n, k = truth["cells"].get((cell["split"], cell["template"]), [0, 0])
            assert (cell["n"], cell["successes"]) == (n, k)
        assert sum(run["outcomes"].values()) == len(truth["by_id"])
    assert (data["runs"][0]["strategy"], data["runs"][1]["strategy"]) == ("cap", "cot")
    assert data["runs"][0]["complete"] is True and data["runs"][0]["wall_s"] > 0
    assert data["runs"][1]["complete"] is False  # --limit 3 of 6
    assert data["comparisons"][0]["overall"]["pairs"] == 3 - sum(
        data["runs"][1]["outcomes"][o] for o in ("llm_error", "infra_error"))
    page = tmp_path / "page.html"
    result = CliRunner().invoke(app, ["report", str(cap), str(cot), "--format", "html",
                                      "--output", str(page), "--image-size", "64"])
    assert result.exit_code == 0, result.output
    assert page.read_text().count("data:image/png;base64,") >= 1 + 9  # chart + 9 befores

"""An `unchecked` episode (a try/chat instruction no checker judged) reads as unchecked in
every format: never a failure, never in n, never a failure kind."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from capbench.report import build_report, load_run, render_html
from tests.report.synth import make_record, write_run

REPO = Path(__file__).resolve().parents[2]
SPLIT, TEMPLATE = "seen_attributes_seen_instructions", "block_direction_of_bowl"


def report(*args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "200", "NO_COLOR": "1"}
    done = subprocess.run([sys.executable, "-m", "capbench", "report", *args], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _run(tmp_path: Path) -> Path:
    outcomes = ["success", "failure", "unchecked", "unchecked", "success"]
    records = [make_record(SPLIT, TEMPLATE, i, o, strategy="cap", model="m")
               for i, o in enumerate(outcomes)]
    return write_run(tmp_path / "chat", records, name="chat", strategy="cap", model="m")


def test_unchecked_episodes_are_out_of_n_and_counted_apart(tmp_path: Path) -> None:
    data = json.loads(report(str(_run(tmp_path)), "--format", "json"))
    (run,) = data["runs"]
    (cell,) = [c for c in run["cells"] if c["template"] == TEMPLATE and c["split"] == SPLIT]
    assert (cell["n"], cell["successes"], cell["unchecked"], cell["excluded"]) == (3, 2, 2, 0)
    assert run["outcomes"]["unchecked"] == 2 and run["outcomes"]["failure"] == 1
    assert sum(run["failure_kinds"].values()) == 1  # the failure, not the unchecked two


def test_markdown_and_terminal_say_unchecked(tmp_path: Path) -> None:
    run = str(_run(tmp_path))
    markdown = report(run, "--format", "markdown")
    assert "66.7% (2/3)" in markdown and "+2 unchecked" in markdown
    summary = next(line for line in markdown.splitlines() if line.startswith("| Run |"))
    assert "unchecked" in summary.split(" | ")
    assert "2 episodes are unchecked" in markdown
    terminal = report(run)
    assert "left out: 2 unchecked" in " ".join(terminal.split())


def test_the_html_gallery_can_filter_unchecked(tmp_path: Path) -> None:
    page = render_html(build_report([load_run(_run(tmp_path))]), imager=None)
    assert '<option value="unchecked">unchecked</option>' in page
    assert 'class="outcome outcome-unchecked">unchecked</span>' in page
    assert ".outcome-unchecked" in page

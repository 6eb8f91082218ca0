"""`capbench tasks`: the overview table, its JSON form and single episodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from capbench.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]


def test_overview_json_lists_cells_and_sampled_instructions():
    result = runner.invoke(app, ["tasks", "--suite", "fig2", "--examples", "2", "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["suites"] == {"table6": 22, "fig2": 6, "paraphrase": 22, "clutter": 22,
                              "noise_5mm": 22, "noise_10mm": 22, "noise_20mm": 22}
    assert len(data["cells"]) == 6
    cell = data["cells"][0]
    assert cell["template"] == "block_direction_of_bowl" and len(cell["examples"]) == 2
    assert cell["examples"][0]["instruction"].startswith("Pick up the block to the ")
    assert data["vocabulary"]["unseen_attributes_seen_instructions"]["directions"] == [
        "bottom", "right"]


def test_overview_table_shows_every_template():
    result = runner.invoke(app, ["tasks", "--examples", "1"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for template in ("pick_place", "nth_block_from_direction", "line", "different_corners"):
        assert template in result.output


def test_show_prints_episode_and_oracle_program():
    episode_id = "unseen_attributes_unseen_instructions/corner_distance_to_bowl/0"
    result = runner.invoke(app, ["tasks", "show", episode_id, "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["id"] == episode_id and "farthest" in data["instruction"]
    assert "put_first_on_second" in data["oracle_program"]
    assert data["may_move"] == [data["goal"]["block"]]  # only the named block
    text = runner.invoke(app, ["tasks", "show", episode_id]).output
    assert f"may move: {data['goal']['block']} (anything else" in text


def test_user_errors_exit_2_without_traceback():
    result = runner.invoke(app, ["tasks", "--suite", "table7"])
    assert result.exit_code == 2 and "valid suites: table6, fig2" in result.output
    result = runner.invoke(app, ["tasks", "show", "pick_place/3"])
    assert result.exit_code == 2 and "<split>/<template>/<index>" in result.output
    assert "Traceback" not in result.output


def test_the_overview_reads_at_80_columns_with_no_word_broken():
    """In a real 80-column terminal: no line wider, every word whole, about a screenful per
    split (the old table was 196 lines with split names broken mid-word)."""
    env = {**os.environ, "COLUMNS": "80", "NO_COLOR": "1", "TERM": "dumb",
           "PYTHONPATH": str(REPO)}
    shown = subprocess.run([sys.executable, "-m", "capbench", "tasks"], env=env,
                           capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    data = json.loads(runner.invoke(app, ["tasks", "--format", "json"]).output)
    lines = shown.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    assert len(lines) <= 100, len(lines)
    words = {w for cell in data["cells"] for text in (
        cell["split"], cell["template"] + ":", cell["text"],
        *(e["instruction"] for e in cell["examples"])) for w in text.split()}
    broken = {w for w in shown.stdout.split() if w not in words and w != "-"}
    # the suite paragraph ("suite table6, seed 0; suites: ..."), up to its blank line
    head = set(" ".join(lines[:lines.index("")]).split())
    assert broken <= head, sorted(broken - head)
    for cell in data["cells"]:  # every cell and every sampled instruction, in whole
        assert f"  {cell['template']}: " in shown.stdout
        for example in cell["examples"]:
            assert example["instruction"] in " ".join(shown.stdout.split())

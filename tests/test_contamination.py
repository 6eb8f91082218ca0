"""The contamination scan: a planted unseen word is found at its file and line, marks exactly
the cells it gives away, and reaches `validate`, the manifest and the report; the shipped
prompts are clean."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from capbench.cli import app
from capbench.config import parse_config
from capbench.contamination import scan, scan_config
from capbench.policy.lmp import DEFAULT_PROMPT_DIR
from capbench.tasks import SUITES, suite_cells
from capbench.tasks.vocab import SEEN_SEEN, UNSEEN_SEEN, UNSEEN_UNSEEN

TABLE6 = suite_cells("table6")
UNSEEN_CELLS = [f"{c.split}/{c.template}" for c in TABLE6 if c.split != SEEN_SEEN]


def planted(tmp_path: Path, text: str) -> tuple[Path, Path, int]:
    """A copy of the shipped prompts with `text` appended to cap/tabletop_ui.txt."""
    folder = tmp_path / "prompts"
    shutil.copytree(DEFAULT_PROMPT_DIR, folder)
    target = folder / "cap" / "tabletop_ui.txt"
    lines = target.read_text(encoding="utf-8").splitlines()
    target.write_text("\n".join([*lines, text]) + "\n", encoding="utf-8")
    return folder, target, len(lines) + 1


def test_shipped_prompts_and_tools_are_clean() -> None:
    for strategy in ("cap", "cot", "multi_agent"):
        config = parse_config({"name": "x", "strategy": {"name": strategy},
                               "llm": {"backend": "scripted", "model": "scripted"},
                               "tasks": {"suite": "table6", "episodes_per_cell": 1}})
        found = scan_config(config)
        assert found is not None and found.hits == [] and found.cells == []
        assert found.scanned >= 16
    oracle = parse_config({"name": "x", "strategy": {"name": "oracle"},
                           "tasks": {"suite": "table6", "episodes_per_cell": 1}})
    assert scan_config(oracle) is None  # no model, nothing shown


def test_a_planted_pink_contaminates_exactly_the_unseen_colour_cells(tmp_path: Path) -> None:
    folder, target, line = planted(tmp_path, "# put the pink block in the blue bowl.")
    found = scan(folder, {}, TABLE6)
    assert [(h.file, h.line, h.word, h.attribute) for h in found.hits] == [
        (str(target), line, "pink", "colors")]
    assert found.cells == UNSEEN_CELLS and len(found.cells) == 14
    fig2 = scan(folder, {}, SUITES["fig2"])
    assert fig2.cells == [f"{c.split}/{c.template}" for c in SUITES["fig2"]
                          if c.split != SEEN_SEEN] and len(fig2.cells) == 5


@pytest.mark.parametrize(("text", "words", "cells"), [
    ("ret_val = farthest_block", ["farthest"],
     [f"{UNSEEN_SEEN}/block_distance_to_bowl", f"{UNSEEN_UNSEEN}/corner_distance_to_bowl"]),
    ("# move it a lot to the left.", ["a lot"], [f"{UNSEEN_UNSEEN}/magnitude_direction_of_bowl"]),
    ("# put them in a diagonal line.", ["diagonal"], [f"{UNSEEN_UNSEEN}/line"]),
    ("# the Third block.", ["third"], [f"{UNSEEN_SEEN}/nth_block_from_direction"]),
    ("def get_pt_to_the_right(pt):", ["right"],
     [f"{UNSEEN_SEEN}/block_direction_of_bowl", f"{UNSEEN_SEEN}/nth_block_from_direction",
      f"{UNSEEN_UNSEEN}/magnitude_direction_of_bowl"]),
    ("# the grey bowl.", ["gray"], UNSEEN_CELLS),
    ("# put it on the bottom side.", ["bottom side", "bottom"],
     [f"{UNSEEN_SEEN}/all_on_location", f"{UNSEEN_SEEN}/block_direction_of_bowl",
      f"{UNSEEN_SEEN}/block_distance_to_bowl", f"{UNSEEN_SEEN}/nth_block_from_direction",
      f"{UNSEEN_UNSEEN}/stack_on_location", f"{UNSEEN_UNSEEN}/magnitude_direction_of_bowl"]),
    # Seen words that contain or resemble unseen ones are not hits.
    ("# the top right corner, a little to the left; lots of blocks, allotted.", [], []),
    ("# the top-right block.", [], []),
])
def test_each_word_marks_only_the_cells_that_use_it(tmp_path, text, words, cells) -> None:
    folder, _, _ = planted(tmp_path, text)
    found = scan(folder, {}, TABLE6)
    assert sorted(h.word for h in found.hits) == sorted(words)
    assert sorted(found.cells) == sorted(cells)


def test_tool_descriptions_are_scanned() -> None:
    found = scan(None, {"parse_objects": "first line\ne.g. 'cyan block'"}, TABLE6)
    assert [(h.file, h.line, h.word) for h in found.hits] == [("tool:parse_objects", 2, "cyan")]


@pytest.mark.slow
def test_validate_run_and_report_name_the_contamination(tmp_path: Path) -> None:
    folder, target, line = planted(tmp_path, "# put the pink block in the blue bowl.")
    cells = [{"split": UNSEEN_SEEN, "template": "pick_place"},
             {"split": SEEN_SEEN, "template": "pick_place"}]
    strategy = {"name": "cot", "options": {"prompt_dir": str(folder)}}
    config = {"name": "planted", "strategy": strategy,
              "llm": {"backend": "scripted", "model": "scripted"},
              "tasks": {"suite": "table6", "episodes_per_cell": 1, "cells": cells},
              "execution": {"workers": 1}, "output": {"dir": str(tmp_path / "run")}}
    path = tmp_path / "planted.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    cli = CliRunner()
    validated = cli.invoke(app, ["validate", str(path)], env={"COLUMNS": "300"})
    assert validated.exit_code == 0, validated.output
    assert f"{target}:{line}: 'pink' (colors)" in validated.output
    ran = cli.invoke(app, ["run", str(path), "--no-progress"], env={"COLUMNS": "300"})
    assert ran.exit_code == 0, ran.output  # contamination never fails a run
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["contamination"]["cells"] == [f"{UNSEEN_SEEN}/pick_place"]
    assert manifest["contamination"]["hits"][0]["line"] == line
    report = cli.invoke(app, ["report", str(tmp_path / "run"), "--format", "json",
                              "--paper", "table6"])
    data = json.loads(report.output)
    marked = [(c["split"], c["template"]) for c in data["runs"][0]["cells"] if c["contaminated"]]
    assert marked == [(UNSEEN_SEEN, "pick_place")]

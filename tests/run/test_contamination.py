"""The contamination scan: a planted unseen word is found at its file and line, marks exactly
the cells it gives away, and reaches `validate`, the manifest and the report; the shipped
prompts are clean."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from capbench.cli import app
from capbench.policy.lmp import DEFAULT_PROMPT_DIR
from capbench.results.rundir import Contamination
from capbench.run.config import RunConfig, parse_config
from capbench.run.contamination import scan, scan_config
from capbench.run.episode import plan_episodes
from capbench.tasks import SPLIT_VOCAB, suite_cells
from capbench.tasks.vocab import SEEN_SEEN, UNSEEN_SEEN, UNSEEN_UNSEEN

TABLE6 = suite_cells("table6")
SPLITS = [c.split for c in TABLE6]
UNSEEN_CELLS = [f"{c.split}/{c.template}" for c in TABLE6 if c.split != SEEN_SEEN]


def config_of(strategy: str = "cot", episodes: int = 4) -> RunConfig:
    return parse_config({"name": "x", "strategy": {"name": strategy},
                         "llm": {"backend": "scripted", "model": "scripted"},
                         "tasks": {"suite": "table6", "episodes_per_cell": episodes}})


PLAN = plan_episodes(config_of())  # 22 cells x 4, seed 0


def planted(tmp_path: Path, text: str) -> tuple[Path, Path, int]:
    """A copy of the shipped prompts with `text` appended to cap/tabletop_ui.txt."""
    folder = tmp_path / "prompts"
    shutil.copytree(DEFAULT_PROMPT_DIR, folder)
    target = folder / "cap" / "tabletop_ui.txt"
    lines = target.read_text(encoding="utf-8").splitlines()
    target.write_text("\n".join([*lines, text]) + "\n", encoding="utf-8")
    return folder, target, len(lines) + 1


def asking(word: str) -> set[str]:
    """The plan's unseen-split episodes whose instruction holds `word` as a whole word."""
    return {e.id for e in PLAN if e.split != SEEN_SEEN
            and re.search(rf"\b{word}\b", e.instruction.lower())}


def test_shipped_prompts_and_tools_are_clean() -> None:
    for strategy in ("cap", "cot", "multi_agent"):
        config = config_of(strategy, episodes=1)
        found = scan_config(config, plan_episodes(config))
        assert found is not None and found.hits == [] and found.cells == []
        assert found.episodes == {} and found.checked == 22
        assert found.scanned >= 16
    oracle = parse_config({"name": "x", "strategy": {"name": "oracle"},
                           "tasks": {"suite": "table6", "episodes_per_cell": 1}})
    assert scan_config(oracle) is None  # no model, nothing shown


def test_a_planted_pink_flags_only_the_episodes_that_ask_for_pink(tmp_path: Path) -> None:
    folder, target, line = planted(tmp_path, "# put the pink block in the blue bowl.")
    found = scan(folder, {}, SPLITS, PLAN)
    assert [(h.file, h.line, h.word, h.attribute) for h in found.hits] == [
        (str(target), line, "pink", "colors")]
    pink = asking("pink")
    assert found.episodes == dict.fromkeys(pink, ["pink"]) and 0 < len(pink) < 20
    assert found.checked == len(PLAN)
    # Unseen-colour episodes that never say pink stay unseen, though pink is in the split.
    assert len({e.id for e in PLAN if e.split != SEEN_SEEN} - pink) > 40
    flagged_cells = {f"{e.split}/{e.template}" for e in PLAN if e.id in pink}
    suite_order = [f"{c.split}/{c.template}" for c in TABLE6]
    assert found.cells == [c for c in suite_order if c in flagged_cells]
    assert len(found.cells) < 14
    assert scan(folder, {}, SPLITS).episodes is None  # hits only: episodes not checked


def test_a_planted_fourth_flags_the_nth_episodes_that_ask_for_the_fourth(
        tmp_path: Path) -> None:
    folder, _, _ = planted(tmp_path, "# the fourth block from the top.")
    found = scan(folder, {}, SPLITS, PLAN)
    assert sorted(h.word for h in found.hits) == ["fourth"]
    fourth = asking("fourth")
    nth = {e.id for e in PLAN if e.template == "nth_block_from_direction"
           and e.split == UNSEEN_SEEN}
    assert fourth and fourth < nth  # some nth episodes ask for another rank
    assert set(found.episodes or {}) == fourth
    assert found.cells == [f"{UNSEEN_SEEN}/nth_block_from_direction"]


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
def test_each_word_flags_only_episodes_of_the_cells_that_use_it(tmp_path, text, words,
                                                               cells) -> None:
    """Each flagged episode's instruction holds a word found, in a cell whose template can
    say it (the cells listed, which the scan marked whole before episodes were flagged)."""
    folder, _, _ = planted(tmp_path, text)
    found = scan(folder, {}, SPLITS, PLAN)
    assert sorted(h.word for h in found.hits) == sorted(words)
    assert set(found.cells) <= set(cells)
    by_id = {e.id: e for e in PLAN}
    for episode_id, shown in (found.episodes or {}).items():
        assert set(shown) <= set(words)
        instruction = by_id[episode_id].instruction.lower().replace("grey", "gray")
        assert all(word in instruction for word in shown), (episode_id, shown)


def test_tool_descriptions_are_scanned() -> None:
    found = scan(None, {"parse_objects": "first line\ne.g. 'cyan block'"}, SPLITS, PLAN)
    assert [(h.file, h.line, h.word) for h in found.hits] == [("tool:parse_objects", 2, "cyan")]
    assert set(found.episodes or {}) == asking("cyan")


def test_an_older_manifest_with_cells_only_still_reads() -> None:
    older = Contamination.model_validate(
        {"prompt_dir": "/p", "scanned": 1, "cells": [f"{UNSEEN_SEEN}/pick_place"],
         "hits": [{"file": "/p/a.txt", "line": 1, "word": "pink", "attribute": "colors"}]})
    assert older.episodes is None and older.checked is None
    assert "episodes not checked" in older.summary()


@pytest.mark.slow
def test_validate_run_and_report_name_the_contamination(tmp_path: Path) -> None:
    cells = [{"split": UNSEEN_SEEN, "template": "pick_place"},
             {"split": SEEN_SEEN, "template": "pick_place"}]
    config = {"name": "planted", "strategy": {"name": "cot"},
              "llm": {"backend": "scripted", "model": "scripted"},
              "tasks": {"suite": "table6", "episodes_per_cell": 2, "cells": cells},
              "execution": {"workers": 1}, "output": {"dir": str(tmp_path / "run")}}
    plan = plan_episodes(parse_config(config))
    unseen = [e for e in plan if e.split == UNSEEN_SEEN]
    colour = next(c for c in SPLIT_VOCAB[UNSEEN_SEEN].colors
                  if c in unseen[0].instruction and c not in unseen[1].instruction)
    folder, target, line = planted(tmp_path, f"# put the {colour} block in the blue bowl.")
    config["strategy"]["options"] = {"prompt_dir": str(folder)}
    path = tmp_path / "planted.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    cli = CliRunner()
    validated = cli.invoke(app, ["validate", str(path)], env={"COLUMNS": "300"})
    assert validated.exit_code == 0, validated.output
    assert f"{target}:{line}: '{colour}' (colors)" in validated.output
    assert "1 of 4 episode(s) flagged, in 1 cell(s)" in validated.output
    ran = cli.invoke(app, ["run", str(path), "--no-progress"], env={"COLUMNS": "300"})
    assert ran.exit_code == 0, ran.output  # contamination never fails a run
    # Warned once, as the run starts, with the flags of the run's own plan.
    assert ran.output.count("the prompts in use show 1 unseen-split word(s)") == 1
    assert ("1 of 4 episode(s) flagged, in 1 cell(s) (those whose own instruction holds a "
            "word shown)") in ran.output
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["contamination"]["cells"] == [f"{UNSEEN_SEEN}/pick_place"]
    assert manifest["contamination"]["episodes"] == {unseen[0].id: [colour]}
    assert manifest["contamination"]["hits"][0]["line"] == line
    report = cli.invoke(app, ["report", str(tmp_path / "run"), "--format", "json",
                              "--paper", "table6"])
    data = json.loads(report.output)
    marked = [(c["split"], c["template"]) for c in data["runs"][0]["cells"] if c["contaminated"]]
    assert marked == [(UNSEEN_SEEN, "pick_place")]
    assert data["runs"][0]["contamination"]["flagged_by_cell"] == {
        f"{UNSEEN_SEEN}/pick_place": 1}

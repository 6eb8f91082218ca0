"""Strict vs lenient grading, failure kinds, first-attempt success and contamination marks,
in every report format; and version-1 records read sensibly."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.report import build_report, load_run, render_html, to_markdown, to_text
from capbench.report.load import RunLoadError
from tests.report.synth import FIG2_CELLS, make_record, write_run

BDOB = FIG2_CELLS[0]  # seen/block_direction_of_bowl
NTH = FIG2_CELLS[2]  # unseen/nth_block_from_direction


def cli(*args: str) -> str:
    result = CliRunner().invoke(app, ["report", *args], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    return result.output


def record(cell, index, outcome, **grading):
    return make_record(*cell, index, outcome, strategy="cap", model="m", **grading)


@pytest.fixture
def graded_run(tmp_path: Path) -> Path:
    """Cell BDOB: 2 clean successes (one after a repair), 2 collateral, 1 code error;
    cell NTH: 1 success, 1 wrong object, 1 refused. NTH is contaminated."""
    records = [
        record(BDOB, 0, "success", lenient=True),
        record(BDOB, 1, "success", lenient=True, repairs=1),
        record(BDOB, 2, "failure", lenient=True, failure_kind="collateral"),
        record(BDOB, 3, "failure", lenient=True, failure_kind="collateral"),
        record(BDOB, 4, "code_error", error_type="UnknownObjectError"),
        record(NTH, 0, "success", lenient=True),
        record(NTH, 1, "failure", failure_kind="wrong_object"),
        record(NTH, 2, "rejected"),
    ]
    contamination = {
        "prompt_dir": "/p", "scanned": 3, "cells": [f"{NTH[0]}/{NTH[1]}"],
        "hits": [{"file": "/p/cap/tabletop_ui.txt", "line": 7, "word": "pink",
                  "attribute": "colors"}],
    }
    return write_run(tmp_path / "graded", records, name="graded", strategy="cap", model="m",
                     contamination=contamination)


def cells_by_key(data):
    return {(c["split"], c["template"]): c for c in data["runs"][0]["cells"]}


def test_strict_is_the_default_and_lenient_switches(graded_run: Path) -> None:
    strict = json.loads(cli(str(graded_run), "--format", "json"))
    lenient = json.loads(cli(str(graded_run), "--format", "json", "--grading", "lenient"))
    assert (strict["grading"], lenient["grading"]) == ("strict", "lenient")
    s, lo = cells_by_key(strict)[BDOB], cells_by_key(lenient)[BDOB]
    assert (s["n"], s["successes"], lo["successes"]) == (5, 2, 4)
    for cell in (s, lo):  # both verdicts travel in either mode
        assert (cell["strict_successes"], cell["lenient_successes"]) == (2, 4)
    assert (s["first_attempt_successes"], lo["first_attempt_successes"]) == (1, 3)
    kinds = strict["runs"][0]["failure_kinds"]
    assert kinds == {"no_action": 0, "wrong_object": 1, "wrong_place": 0, "collateral": 2,
                     "partial": 0, "code_error": 1, "refused": 1, "timeout": 0,
                     "model_limit": 0}
    assert strict["runs"][0]["error_types"] == {"UnknownObjectError": 1}
    # Under lenient grading collateral moves are successes, so not counted as failures.
    assert lenient["runs"][0]["failure_kinds"]["collateral"] == 0
    assert "Strict grading" in " ".join(strict["footnotes"])
    assert "Grading: lenient" in " ".join(lenient["footnotes"])


def test_terminal_and_markdown_show_both_gradings_and_kinds(graded_run: Path) -> None:
    report = build_report([load_run(graded_run)])
    markdown = to_markdown(report)
    assert "| Grading |" in markdown
    assert "success, lenient" in markdown and "first-attempt success (strict)" in markdown
    assert "goal met, but other objects moved" in markdown and "UnknownObjectError" in markdown
    assert "wrong object moved" in markdown and "the sandbox refused the code" in markdown
    for terminal in (to_text(report), cli(str(graded_run))):
        line = " ".join(terminal.split())  # the per-run block wraps
        assert "strict 3/8, lenient 5/8, first attempt 2/8" in line
        kinds = "1 wrong_object, 2 collateral, 1 code_error (UnknownObjectError 1), 1 refused"
        assert kinds in line
    lenient = " ".join(cli(str(graded_run), "--grading", "lenient").split())
    assert "62.5% (5/8)" in lenient and "collateral" not in lenient.split("failures")[-1]


def test_contaminated_cells_are_marked_in_every_format(graded_run: Path) -> None:
    data = json.loads(cli(str(graded_run), "--format", "json"))
    marks = {key: c["contaminated"] for key, c in cells_by_key(data).items()}
    assert marks[NTH] is True and sum(marks.values()) == 1
    assert data["runs"][0]["contamination"]["hits"][0]["line"] == 7
    note = next(n for n in data["footnotes"] if "contaminated" in n)
    assert "/p/cap/tabletop_ui.txt:7: 'pink' (colors)" in note
    rows = list(csv.DictReader(io.StringIO(cli(str(graded_run), "--format", "csv"))))
    label = data["runs"][0]["label"]
    flagged = [(r["split"], r["template"]) for r in rows if r[f"{label} contaminated"] == "yes"]
    assert flagged == [NTH]
    report = build_report([load_run(graded_run)])
    for text in (to_text(report), to_markdown(report),
                 render_html(report, imager=None, gallery_max=10)):
        assert text.count("(1/3)†") == 1 and "(2/5)†" not in text
        assert "contaminated cells" in text or "1/6 cells contaminated" in text


def test_flagged_episodes_are_counted_and_mark_their_cells_in_every_format(
        graded_run: Path, tmp_path: Path) -> None:
    """A manifest with per-episode flags: one NTH episode of three is flagged, so NTH is
    marked with 1/3 and the run shows 1/8 episodes; the older per-cell form (the fixture's)
    still reads, with no episode count."""
    run = load_run(graded_run)
    nth_one = next(r.id for r in run.records if (r.split, r.template) == NTH and r.index == 1)
    contamination = {
        "prompt_dir": "/p", "scanned": 3, "cells": [f"{NTH[0]}/{NTH[1]}"], "checked": 8,
        "episodes": {nth_one: ["fourth"], "not/in/this/run": ["pink"]},
        "hits": [{"file": "/p/cap/tabletop_ui.txt", "line": 2, "word": "fourth",
                  "attribute": "nths"}],
    }
    flagged = write_run(tmp_path / "flagged", list(run.records), name="flagged",
                        strategy="cap", model="m", contamination=contamination)
    data = json.loads(cli(str(flagged), "--format", "json"))
    cells = cells_by_key(data)
    assert (cells[NTH]["contaminated"], cells[BDOB]["contaminated"]) == (True, False)
    found = data["runs"][0]["contamination"]
    assert (found["flagged_in_run"], found["flagged_by_cell"]) == (1, {f"{NTH[0]}/{NTH[1]}": 1})
    note = next(n for n in data["footnotes"] if "contaminated" in n)
    assert "to 1 of 8 episodes" in note and f"{NTH[0]}/{NTH[1]} 1/3" in note
    report = build_report([load_run(flagged)])
    for text in (to_text(report), to_markdown(report),
                 render_html(report, imager=None, gallery_max=10)):
        assert text.count("(1/3)†") == 1
        flat = " ".join(text.split())
        assert "contaminated episodes" in flat or "1/8 episodes in 1/6 cells contaminated" in flat
    older = json.loads(cli(str(graded_run), "--format", "json"))
    assert older["runs"][0]["contamination"]["flagged_in_run"] is None
    assert older["runs"][0]["contamination"]["flagged_by_cell"] == {f"{NTH[0]}/{NTH[1]}": None}
    assert "older run" in " ".join(older["footnotes"])


def test_html_gallery_filters_by_failure_kind(graded_run: Path) -> None:
    page = render_html(build_report([load_run(graded_run)]), imager=None, gallery_max=50)
    assert 'id="filter-kind"' in page and '<option value="collateral">' in page
    assert page.count('data-kind="collateral"') == 2
    assert page.count('data-kind="code_error"') == 1
    assert "the code raised an error: UnknownObjectError" in page


def v1_line(outcome: str, *, success: bool, disturbed: list[str], reason: str = "r",
            index: int = 0) -> str:
    data = json.loads(record(BDOB, index, outcome).model_dump_json())
    for field in ("lenient", "failure_kind", "error_type", "repairs"):
        del data[field]
    data.update(version=1, success=success, disturbed=disturbed, reason=reason)
    return json.dumps(data)


def test_version_1_records_are_upgraded_on_read(tmp_path: Path) -> None:
    lines = [
        v1_line("success", success=True, disturbed=[], index=0),
        v1_line("success", success=True, disturbed=["red block"], index=1),
        v1_line("failure", success=False, disturbed=[], index=2),
        v1_line("code_error", success=False, disturbed=[], index=3,
                reason="NameError: name 'objects' is not defined (line 1)"),
    ]
    run_dir = tmp_path / "old"
    write_run(run_dir, [], name="old", strategy="cap", model="m", extra_lines=lines)
    records = {r.index: r for r in load_run(run_dir).records}
    assert (records[0].success, records[0].lenient, records[0].failure_kind) == (True, True, None)
    assert (records[1].outcome, records[1].success, records[1].lenient,
            records[1].failure_kind) == ("failure", False, True, "collateral")
    assert records[2].failure_kind is None  # version 1 did not say which goal failed
    assert (records[3].failure_kind, records[3].error_type) == ("code_error", "NameError")
    assert all(r.version == 3 and (r.suite_version, r.physics_version) == (1, 1)
               for r in records.values())  # written back, read once more
    again = [type(r).model_validate_json(r.model_dump_json()) for r in records.values()]
    assert again == list(records.values())
    text = to_markdown(build_report([load_run(run_dir)]))
    assert "not classified (version-1 records)" in text


def test_unknown_record_version_is_refused(tmp_path: Path) -> None:
    line = v1_line("success", success=True, disturbed=[]).replace('"version": 1', '"version": 9')
    run_dir = write_run(tmp_path / "future", [], name="f", strategy="cap", model="m",
                        extra_lines=[line])
    with pytest.raises(RunLoadError, match=r"reads versions \[1, 2, 3\]"):
        load_run(run_dir)

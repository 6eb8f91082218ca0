"""The chance floor beside every cell: the stronger no-model baseline on the same episodes,
a one-sided exact McNemar test against it, and the mark on a cell not above it."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.report import build_report, load_run, render_html, to_text
from capbench.report.floor import ALPHA
from capbench.report.grid import AT_FLOOR
from capbench.report.stats import mcnemar_one_sided
from capbench.results.record import EpisodeRecord
from tests.report.synth import FIG2_CELLS, make_record, write_floor_cache, write_run

AT, ABOVE = FIG2_CELLS[2], FIG2_CELLS[1]  # nth and block_direction, unseen attributes
N = 15


def cli(*args: str, width: int = 200) -> str:
    result = CliRunner().invoke(app, ["report", *args], env={"COLUMNS": str(width)})
    assert result.exit_code == 0, result.output
    return result.output


def _ids(cell: tuple[str, str]) -> list[str]:
    return [f"{cell[0]}/{cell[1]}/{i}" for i in range(N)]


@pytest.fixture
def floored(tmp_path: Path) -> Path:
    """A run equal to its floor in AT (9/15 against shallow's 9/15 on the same episodes)
    and far above it in ABOVE (15/15 against 0/15); random is weaker everywhere."""
    run_ok = {**{i: k < 9 for k, i in enumerate(_ids(AT))},
              **dict.fromkeys(_ids(ABOVE), True)}
    records = [make_record(s, t, i, "success" if run_ok.get(f"{s}/{t}/{i}", i < 5) else
                           "failure", strategy="cot", model="m")
               for s, t in FIG2_CELLS for i in range(N)]
    run = write_run(tmp_path / "run", records, name="run", strategy="cot", model="m")
    ids = [r.id for r in records]
    write_floor_cache(run, "shallow", {i: i in _ids(AT) and int(i.rsplit("/", 1)[1]) < 9
                                       for i in ids})
    write_floor_cache(run, "random", {i: i.endswith("/0") for i in ids})
    return run


def _json_cells(data: dict) -> dict[tuple[str, str], dict]:
    return {(c["split"], c["template"]): c for c in data["runs"][0]["cells"]}


def test_mcnemar_one_sided_matches_the_binomial_tail() -> None:
    assert mcnemar_one_sided(0, 0) == 1.0
    assert mcnemar_one_sided(5, 0) == pytest.approx(1 / 32)
    assert mcnemar_one_sided(0, 5) == 1.0
    assert mcnemar_one_sided(4, 1) == pytest.approx(6 / 32)
    assert mcnemar_one_sided(9, 1) == pytest.approx(11 / 1024)
    with pytest.raises(ValueError):
        mcnemar_one_sided(-1, 0)


def test_json_gives_the_floor_and_marks_only_the_cell_at_it(floored: Path) -> None:
    cells = _json_cells(json.loads(cli(str(floored), "--format", "json")))
    at, above = cells[AT], cells[ABOVE]
    assert at["successes"] == 9 and at["floor"]["baseline"] == "shallow"
    assert (at["floor"]["successes"], at["floor"]["pairs"], at["floor"]["p_value"]) == (9, N, 1.0)
    assert at["above_floor"] is False
    assert at["floor"]["baselines"] == {"random": {"successes": 1, "success_rate": 1 / N},
                                        "shallow": {"successes": 9, "success_rate": 9 / N}}
    assert above["successes"] == N and above["floor"]["successes"] == 1  # random's episode 0
    assert above["floor"]["p_value"] == pytest.approx(mcnemar_one_sided(14, 0))
    assert above["above_floor"] is True


def test_the_stronger_baseline_is_the_floor(floored: Path) -> None:
    """Against random alone AT would pass (9 against 1 of 15); against shallow it does not."""
    random_only = build_report([load_run(floored)], floor_baselines=("random",))
    assert random_only.runs[0].floor.cells[AT].above is True  # the test could fail
    both = build_report([load_run(floored)])
    stat = both.runs[0].floor.cells[AT]
    assert stat.baseline == "shallow" and stat.above is False and stat.p_value >= ALPHA


def test_every_format_shows_the_floor_and_the_mark(floored: Path) -> None:
    """Terminal (at 80 columns too), markdown, CSV and HTML: the floor beside the cell, and
    the mark on AT's cell only."""
    at_text, above_text = "60.0% (9/15)", "100.0% (15/15)"
    markdown = cli(str(floored), "--format", "markdown")
    row_at = next(line for line in markdown.splitlines() if "&lt;nth&gt;" in line)
    assert f"{at_text}{AT_FLOOR}" in row_at and "shallow 60.0% (9/15), p=1.000" in row_at
    row_above = next(line for line in markdown.splitlines()
                     if line.startswith("| Pick up the block to the &lt;direction&gt;")
                     and above_text in line)
    assert AT_FLOOR not in row_above and "random 6.7% (1/15), p=0.000" in row_above
    assert "(1) floor" in markdown and "not significantly above the chance floor" in markdown
    for width in (80, 200):
        text = cli(str(floored), width=width)
        assert max(map(len, text.splitlines())) <= width
        lines = text.splitlines()
        t2 = next(line for line in lines if line.startswith("T2 "))  # nth: AT's template
        assert AT_FLOOR in t2 and re.search(r"60% p=1\.00|shallow 60\.0%", t2), t2
        t1 = [line for line in lines if line.startswith("T1 ")]
        assert any(re.search(r"7% p=0\.00|random 6\.7%", line) and AT_FLOOR not in line
                   for line in t1), t1
        assert any("not above floor (i)" in line or "above the chance floor" in line
                   for line in lines)
    rows_csv = list(csv.DictReader(io.StringIO(cli(str(floored), "--format", "csv"))))
    label = "cot (api_doc) · m"
    by_key = {(r["split"], r["template"]): r for r in rows_csv}
    assert by_key[AT][f"{label} floor baseline"] == "shallow"
    assert by_key[AT][f"{label} floor %"] == "60.0" and by_key[AT][f"{label} above floor"] == "no"
    assert by_key[ABOVE][f"{label} above floor"] == "yes"
    page = render_html(build_report([load_run(floored)]), imager=None, gallery_max=4)
    assert f"60.0% (9/15){AT_FLOOR}" in page and f"100.0% (15/15){AT_FLOOR}" not in page
    assert '<span class="floor">floor shallow 60.0% (9/15), p=1.000</span>' in page
    assert "(1) floor" not in page  # in the run's own cell, not a column of its own


def test_a_run_without_floors_says_so_and_marks_nothing(tmp_path: Path) -> None:
    """Synthetic runs have no suite seed in their config, so no floor can be computed."""
    records = [make_record(s, t, i, "failure", strategy="cot", model="m")
               for s, t in FIG2_CELLS for i in range(3)]
    run = write_run(tmp_path / "bare", records, name="bare", strategy="cot", model="m")
    data = json.loads(cli(str(run), "--format", "json"))
    assert all(c["floor"]["pairs"] == 0 and c["above_floor"] is None
               for c in data["runs"][0]["cells"])
    assert data["runs"][0]["floor_missing"] == 18
    assert any("18 of 18 attempts have no floor" in n and "suite seed" in n
               for n in data["footnotes"])
    assert AT_FLOOR not in to_text(build_report([load_run(run)])).split("1. Cells")[0]


def _with(record: EpisodeRecord, **update: object) -> EpisodeRecord:
    return record.model_copy(update=update)


def test_floors_of_other_seeds_versions_or_scenes_do_not_count(floored: Path,
                                                               tmp_path: Path) -> None:
    """The same ids under another episode seed, physics version or scene (a suite change
    nobody versioned) are other episodes: the floor cache copied beside them is unused."""
    run = load_run(floored)
    changes = {"seed": lambda r: {"seed": r.seed + 1},
               "physics": lambda r: {"physics_version": r.physics_version + 1},
               "scene": lambda r: {"instruction": r.instruction + " again"}}
    for field, change in changes.items():
        other = write_run(tmp_path / field, [_with(r, **change(r)) for r in run.records],
                          name=field, strategy="cot", model="m")
        for baseline in ("shallow", "random"):
            (other / "floor" / baseline).mkdir(parents=True)
            for name in ("episodes.jsonl", "config.resolved.yaml", "manifest.json"):
                source = floored / "floor" / baseline / name
                (other / "floor" / baseline / name).write_bytes(source.read_bytes())
        column = build_report([load_run(other)]).runs[0]
        assert column.floor.overall.pairs == 0 and column.floor.missing == len(run.records)


def test_an_old_run_gets_no_floor_and_the_report_says_why(tmp_path: Path) -> None:
    """Records of version 2 read as suite and physics version 1: no floor of this capbench
    matches them, and the footnote names the versions."""
    records = [make_record(s, t, i, "success", strategy="cap", model="m")
               for s, t in FIG2_CELLS for i in range(2)]
    run = write_run(tmp_path / "old", records, name="old", strategy="cap", model="m")
    lines = (run / "episodes.jsonl").read_text().splitlines()
    old = [json.dumps({**{k: v for k, v in json.loads(line).items()
                          if k not in ("suite_version", "physics_version")}, "version": 2})
           for line in lines]
    (run / "episodes.jsonl").write_text("\n".join(old) + "\n")
    data = json.loads(cli(str(run), "--format", "json"))
    assert data["runs"][0]["suite_versions"] == [1] and data["runs"][0]["physics_versions"] == [1]
    gap = data["runs"][0]["floor_gap"]
    assert "suite v1/physics v1" in gap and "must match its run's versions" in gap


def test_runs_of_other_versions_are_not_paired_and_the_report_says_so(
        floored: Path, tmp_path: Path) -> None:
    """Version 3 (this run's) against version 2 (the physics before it): never paired."""
    run = load_run(floored)
    assert {r.physics_version for r in run.records} == {3}
    older = [_with(r, physics_version=2) for r in run.records]
    other = write_run(tmp_path / "older", older, name="older", strategy="cap", model="m")
    data = json.loads(cli(str(floored), str(other), "--format", "json"))
    assert data["comparisons"] == [] and data["unpaired"] == ["cap (no api_doc, fewshot "
                                                              "script) · m"]
    notes = " ".join(data["footnotes"])
    assert "Runs of different suite or physics versions are side by side" in notes
    assert "physics v3" in notes and "physics v2" in notes
    # Half of the episodes of the other version: those are refused, the rest paired.
    half = [_with(r, physics_version=2) if r.index % 2 else r
            for r in run.records]
    mixed = write_run(tmp_path / "mixed", half, name="mixed", strategy="cap", model="m")
    data = json.loads(cli(str(floored), str(mixed), "--format", "json"))
    overall = data["comparisons"][0]["overall"]
    assert overall["refused"] == sum(r.index % 2 for r in run.records)
    assert overall["pairs"] == len(run.records) - overall["refused"]
    assert any(f"{overall['refused']} episodes share an id but not" in n
               for n in data["footnotes"])
    markdown = cli(str(floored), str(mixed), "--format", "markdown")
    assert "suite v2, physics v2+v3" in markdown  # the versions per run

"""Every format shows the same numbers, and they are the numbers in episodes.jsonl."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.report import build_report, load_run, mcnemar_exact, to_text, wilson_interval
from capbench.report.paper import SPLIT_TITLES, load_paper
from tests.report.conftest import RunFactory
from tests.report.synth import NOT_POLICY, direct_counts

CELL = re.compile(r"(\d+\.\d)% \((\d+)/(\d+)\)")


def markdown_rows(markdown: str) -> dict[tuple[str, str], str]:
    """Template rows of the markdown table by (split, template), following the split rows."""
    splits = {f"**{title}**": split for split, title in SPLIT_TITLES.items()}
    templates = {row.text.replace("<", "&lt;").replace(">", "&gt;"): row.template
                 for row in load_paper("fig2").rows}
    found, split = {}, None
    for line in markdown.splitlines():
        first = line.split(" | ")[0].removeprefix("| ")
        split = splits.get(first, split)
        if first in templates:
            found[(split, templates[first])] = line
    return found


def cli(*args: str) -> str:
    result = CliRunner().invoke(app, ["report", *args])
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture
def two_runs(make_run: RunFactory) -> tuple[Path, Path]:
    first = make_run("base", "cap", "scripted/cap", seed=1, p=0.55, replayed=1)
    second = make_run("other", "multi_agent", "scripted/multi", seed=2, p=0.8, cost=None,
                      status="running", planned=120)
    with (second / "episodes.jsonl").open("a") as handle:  # a torn line, as after a kill
        handle.write('{"version": 1, "id": "seen_attr')
    return first, second


def test_json_matches_direct_count(two_runs: tuple[Path, Path]) -> None:
    data = json.loads(cli(*map(str, two_runs), "--format", "json"))
    assert set(data) >= {"runs", "paper"}
    for run_dir, run in zip(two_runs, data["runs"], strict=True):
        truth = direct_counts(run_dir)
        assert set(run) >= {"path", "name", "strategy", "model", "complete", "cells",
                            "outcomes", "cost_usd", "tokens"}
        assert len(run["cells"]) == 6
        for cell in run["cells"]:
            n, k = truth["cells"][(cell["split"], cell["template"])]
            interval = wilson_interval(k, n)
            assert (cell["n"], cell["successes"]) == (n, k)
            assert cell["success_rate"] == pytest.approx(k / n)
            assert (cell["ci_low"], cell["ci_high"]) == (interval.low, interval.high)
        assert run["outcomes"] == {o: truth["outcomes"].get(o, 0) for o in run["outcomes"]}
        assert sum(run["outcomes"].values()) == len(truth["by_id"])
        assert run["tokens"] == truth["tokens"]
        assert run["cost_usd"] == pytest.approx(truth["cost"])
    assert data["runs"][0]["complete"] is True and data["runs"][1]["complete"] is False
    assert data["runs"][1]["cost_complete"] is False and data["runs"][0]["replayed_calls"] == 90
    paper = {p["column"]: p for p in data["paper"]}
    assert paper["original_cap"]["published"] is True
    assert paper["original_cap"]["cells"][0]["success_rate"] == pytest.approx(0.72)


def test_paired_comparison_matches_direct_count(two_runs: tuple[Path, Path]) -> None:
    data = json.loads(cli(*map(str, two_runs), "--format", "json"))
    base, other = (direct_counts(d)["by_id"] for d in two_runs)
    pairs = [(base[i]["outcome"], other[i]["outcome"]) for i in base
             if i in other and base[i]["outcome"] not in NOT_POLICY
             and other[i]["outcome"] not in NOT_POLICY]
    only_base = sum(a == "success" != b for a, b in pairs)
    only_other = sum(b == "success" != a for a, b in pairs)
    overall = data["comparisons"][0]["overall"]
    assert (overall["pairs"], overall["only_base"], overall["only_other"]) == (
        len(pairs), only_base, only_other)
    assert overall["p_value"] == mcnemar_exact(only_base, only_other)
    assert overall["diff"] == pytest.approx((only_other - only_base) / len(pairs))
    per_cell = sum(c["pairs"] for c in data["comparisons"][0]["cells"])
    assert per_cell == len(pairs)


def test_csv_markdown_and_table_match_json(two_runs: tuple[Path, Path]) -> None:
    runs = [str(p) for p in two_runs]
    data = json.loads(cli(*runs, "--format", "json"))
    labels = [r["label"] for r in data["runs"]]
    rows = list(csv.DictReader(io.StringIO(cli(*runs, "--format", "csv"))))
    markdown = cli(*runs, "--format", "markdown")
    text = to_text(build_report([load_run(p) for p in two_runs]))
    md_rows = markdown_rows(markdown)
    for i, (run, label) in enumerate(zip(data["runs"], labels, strict=True)):
        for cell in run["cells"]:
            key = (cell["split"], cell["template"])
            line = next(r for r in rows if (r["split"], r["template"]) == key)
            assert int(line[f"{label} successes"]) == cell["successes"]
            assert int(line[f"{label} n"]) == cell["n"]
            assert float(line[f"{label} success %"]) == round(100 * cell["success_rate"], 1)
            assert float(line[f"{label} ci95 low"]) == round(cell["ci_low"], 4)
            found = CELL.findall(md_rows[key])[i]
            assert found == (f"{100 * cell['success_rate']:.1f}", str(cell["successes"]),
                             str(cell["n"]))
            expected = f"({cell['successes']}/{cell['n']}) [{100 * cell['ci_low']:.1f}–"
            assert expected in md_rows[key] and expected in text
        for total in run["totals"]:
            line = next(r for r in rows if (r["split"], r["template"]) == (total["split"],
                                                                          "total"))
            assert int(line[f"{label} successes"]) == total["successes"]
            assert total["n"] == sum(c["n"] for c in run["cells"]
                                     if c["split"] == total["split"])
    assert "in progress, 90/120 episodes" in markdown and "in progress, 90/120" in text
    assert "torn and skipped" in markdown
    assert any(f"are excluded; re-run them with `capbench resume {run} --retry-errors`"
               in markdown for run in runs)  # the exact command, for that run


def test_table6_layout_and_cells_outside_it(make_run: RunFactory) -> None:
    cells = [r.key for r in load_paper("table6").rows]
    run_dir = make_run("t6", "cap", "scripted/cap", cells=cells, per_cell=4)
    data = json.loads(cli(str(run_dir), "--format", "json"))
    assert data["layout"] == "table6" and len(data["runs"][0]["cells"]) == 22
    fig2 = json.loads(cli(str(run_dir), "--format", "json", "--paper", "fig2"))
    assert len(fig2["runs"][0]["cells"]) == 6
    assert sum(c["episodes"] for c in fig2["runs"][0]["outside_layout"]) == 16 * 4
    assert any("outside this layout" in note for note in fig2["footnotes"])
    markdown = cli(str(run_dir), "--format", "markdown", "--paper", "table6")
    assert "NL Planner (published)" in markdown and "(mean of 5)" in markdown


def test_output_file_and_plot(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    terminal = CliRunner().invoke(app, ["report", *map(str, two_runs)],
                                  env={"COLUMNS": "250"}).output
    assert "Success by template, in the layout of the multi-agent paper's Fig. 2" in terminal
    assert "All splits" in terminal and "in progress" in terminal
    out, plot = tmp_path / "out" / "table.txt", tmp_path / "chart.png"
    cli(*map(str, two_runs), "--output", str(out), "--plot", str(plot))
    assert "Success by template" in out.read_text()
    assert plot.read_bytes().startswith(b"\x89PNG")


def test_missing_run_is_a_clean_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(tmp_path / "missing")])
    message = " ".join(result.output.split())  # rich wraps long messages
    assert result.exit_code == 1
    assert "does not exist; pass the output directory" in message and "Traceback" not in message
    result = CliRunner().invoke(app, ["report", str(tmp_path), "--format", "html"])
    assert result.exit_code == 1 and "no episodes.jsonl" in " ".join(result.output.split())


def test_run_labels_show_what_the_strategy_was_told(make_run: RunFactory) -> None:
    """An ablation pair differs only in its options: its columns are told apart by them,
    not by run names."""
    off = make_run("off", "cap", "m", strategy_options={"api_doc": False})
    on = make_run("on", "cap", "m", strategy_options={"api_doc": True, "fewshot": "turns"})
    data = json.loads(cli(str(off), str(on), "--format", "json"))
    assert [run["label"] for run in data["runs"]] == [
        "cap (no api_doc, fewshot script) · m", "cap (api_doc, fewshot turns) · m"]
    assert "cap (api_doc, fewshot turns) · m" in cli(str(off), str(on), "--format", "markdown")


def test_runs_without_shared_episodes_get_no_paired_test(make_run: RunFactory) -> None:
    cells = [r.key for r in load_paper("fig2").rows]
    first = make_run("first", "cap", "m1", cells=cells[:3], per_cell=3)
    second = make_run("second", "cot", "m2", cells=cells[3:], per_cell=3)
    data = json.loads(cli(str(first), str(second), "--format", "json"))
    assert data["layout"] == "fig2" and data["comparisons"] == []
    assert data["unpaired"] == ["cot (api_doc) · m2"]
    assert any("No paired test for cot (api_doc) · m2" in note for note in data["footnotes"])

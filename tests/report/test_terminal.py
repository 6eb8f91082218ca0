"""The terminal report fits the terminal: no line wider than it, one line per cell."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from capbench.cli import app
from capbench.report import build_report, load_paper, load_run, to_json
from capbench.report.terminal import RUN_FACTS, choose_fit
from tests.report.conftest import RunFactory
from tests.report.synth import FIG2_CELLS, SYNTH_VERSIONS, make_record, write_floor_cache, write_run

TABLE6 = [r.key for r in load_paper("table6").rows]


def render(runs: list[Path], width: int, paper: str | None = None) -> list[str]:
    result = CliRunner().invoke(app, ["report", *map(str, runs),
                                      *(["--paper", paper] if paper else [])],
                                env={"COLUMNS": str(width)})
    assert result.exit_code == 0, result.output
    return result.output.splitlines()


def _long_path(make_run: RunFactory, name: str, *args: object, **kwargs: object) -> Path:
    """Runs in a deep folder, so the run block must wrap its path line too."""
    return make_run(f"{'deep/' * 12}{name}", *args, **kwargs)


@pytest.mark.parametrize("width", [80, 120])
def test_one_fig2_run_fits_in_about_forty_lines(tmp_path: Path, width: int,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Like the demo: the multi-agent chain, 5 episodes per Fig. 2 cell, all replayed,
    reported as `capbench report results/demo`."""
    records = [make_record(split, template, i, "success" if i else "failure",
                           strategy="multi_agent", model="scripted", cost=0.0, replayed=1)
               for split, template in FIG2_CELLS for i in range(5)]
    demo = write_run(tmp_path / "results" / "demo", records, name="demo",
                     strategy="multi_agent", model="scripted")
    for baseline, below in (("random", 1), ("shallow", 2)):  # as the shipped floors give
        write_floor_cache(demo, baseline, {r.id: r.index < below for r in records})
    monkeypatch.chdir(tmp_path)
    run = Path("results/demo")
    lines = render([run], width)
    assert max(map(len, lines)) <= width
    assert len(lines) <= 43
    data = to_json(build_report([load_run(run)]))["runs"][0]
    # One line per cell: the row key, the measured cell, its floor and the four published
    # numbers.
    for cell, key in zip(data["cells"], ["T1", "T1", "T2", "T3", "T4", "T5"], strict=True):
        shown = f"{100 * cell['success_rate']:.1f}% ({cell['successes']}/{cell['n']})‡ ["
        floor = f"{100 * cell['floor']['success_rate']:.0f}% p="
        assert sum(line.startswith(key) and shown in line and floor in line
                   and line.count("%") == 6 for line in lines) >= 1, (key, shown, lines)
    # The seen split has one row, so its Total (the same numbers) is left out; two remain.
    assert sum(line.startswith("Total ") for line in lines) == 2
    legend = [line for line in lines if re.match(r"T\d  [A-Z]", line)]
    assert legend[0].startswith("T1  Pick up the block to the <direction> of the <bowl>")
    assert any(line.startswith("Published in the multi-agent paper's Fig. 2: P1 CaP")
               for line in lines)
    versions = ", ".join(f"{k} {SYNTH_VERSIONS[k]}" for k in ("capbench", "litellm", "pybullet"))
    assert any(versions in line for line in lines)


@pytest.mark.parametrize("width", [80, 120])
def test_many_runs_on_table6_never_overflow(make_run: RunFactory, width: int) -> None:
    runs = [_long_path(make_run, f"run{i}", s, f"provider/some-long-model-name-{i}",
                       cells=TABLE6, per_cell=10, seed=i)
            for i, s in enumerate(["cap", "cot", "multi_agent", "cap"])]
    lines = render(runs, width)
    assert max(map(len, lines)) <= width, max(lines, key=len)
    assert sum(line.startswith("Run (") and "some-long-model-name" in line for line in lines) == 4
    assert any("Not shown at" in line for line in lines)  # something had to go, and says so


def test_wider_terminals_show_more(make_run: RunFactory) -> None:
    first = make_run("a", "cap", "m1", per_cell=15)
    second = make_run("b", "cot", "m2", per_cell=15, seed=1, p=0.8)
    report = build_report([load_run(first), load_run(second)])
    fits = [choose_fit(report, width)[0] for width in (60, 80, 120, 400)]
    assert fits[-1].keyed is False  # the paper's row texts, as a file gets them
    assert not fits[0].style.published or not fits[0].style.comparisons
    wide = render([first, second], 400)
    assert any(line.startswith("Pick up the block to the <direction>") for line in wide)
    assert not any(re.match(r"T\d  [A-Z]", line) for line in wide)  # no legend needed
    assert all(len(line) <= 80 for line in render([first, second], 80))


def test_a_run_without_recorded_versions_says_so(make_run: RunFactory) -> None:
    run = make_run("old", "cap", "m", per_cell=3, versions={})
    assert any("versions: not recorded" in line for line in render([run], 80))


def test_run_facts_are_an_extension_point(make_run: RunFactory,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    run = make_run("x", "cap", "m", per_cell=3)
    monkeypatch.setattr("capbench.report.terminal.RUN_FACTS",
                        [*RUN_FACTS, lambda _report, column: f"fact about {column.run.name}"])
    from capbench.report.terminal import render_terminal

    console = Console(file=io.StringIO(), width=80, color_system=None, record=True)
    console.print(render_terminal(build_report([load_run(run)]), 80))
    assert "    fact about x" in console.export_text().splitlines()

"""The report's robustness-suite tables and noise plot (docs/suites.md): each suite run
beside the standard run of the same strategy and model, paired by episode, and a floor
never taken from episodes that saw other perception."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from capbench.core.errors import CapbenchError
from capbench.report import build_report, load_run, noise_plot_png, to_json, to_markdown
from capbench.report.floor import scene_digest
from capbench.report.plot import noise_points
from capbench.report.stats import mcnemar_exact
from capbench.results.record import EpisodeRecord
from tests.report.synth import TABLE6_CELLS, make_record, write_run

PER_CELL = 4
# Whether the episode `index` of the n-th cell succeeds.
Verdict = Callable[[int, int], bool]


def _records(suite: str, model: str, ok: Verdict) -> list[EpisodeRecord]:
    return [make_record(split, template, i, "success" if ok(n, i) else "failure",
                        strategy="cot", model=model).model_copy(update={"suite": suite})
            for n, (split, template) in enumerate(TABLE6_CELLS) for i in range(PER_CELL)]


def _run(tmp_path: Path, name: str, suite: str, model: str, ok: Verdict) -> Path:
    return write_run(tmp_path / name, _records(suite, model, ok), name=name, strategy="cot",
                     model=model)


@pytest.fixture
def runs(tmp_path: Path) -> dict[str, Path]:
    return {
        "standard": _run(tmp_path, "std", "table6", "m1", lambda n, i: i < 3),
        "other_model": _run(tmp_path, "std2", "table6", "m2", lambda n, i: True),
        "paraphrase": _run(tmp_path, "para", "paraphrase", "m1", lambda n, i: i < 3 - n % 2),
        "noise": _run(tmp_path, "noise", "noise_10mm", "m1", lambda n, i: i < 2),
    }


def test_a_suite_run_pairs_with_the_standard_run_of_its_own_model(runs) -> None:
    loaded = [load_run(runs[k]) for k in ("standard", "other_model", "paraphrase", "noise")]
    report = build_report(loaded, floor_baselines=())
    assert [t.suite for t in report.suites] == ["paraphrase", "noise_10mm"]
    entry = report.suites[0].entries[0]
    assert (entry.number, entry.standard) == (3, 1)  # m1's table6 run, not m2's
    assert entry.comparison is not None
    base, other = loaded[0].records, {r.id: r for r in loaded[2].records}
    only_base = sum(r.success and not other[r.id].success for r in base)
    only_other = sum(other[r.id].success and not r.success for r in base)
    overall = entry.comparison.overall
    assert (overall.pairs, overall.only_base, overall.only_other) == (
        len(base), only_base, only_other)
    assert only_base > 0
    assert overall.p_value == pytest.approx(mcnemar_exact(only_base, only_other))
    assert report.suites[1].sigma_m == 0.01


def test_suite_tables_in_markdown_and_json(runs) -> None:
    loaded = [load_run(runs[k]) for k in ("standard", "paraphrase")]
    report = build_report(loaded, floor_baselines=())
    text = to_markdown(report)
    assert "**Robustness suite paraphrase: the instruction in held-out wordings**" in text
    assert "| Template | (1) standard | (2) paraphrase | (2) floor | Δ (2) − (1) |" in text
    data = to_json(report)
    suite = data["suites"][0]
    assert (suite["suite"], suite["runs"][0]["run"], suite["runs"][0]["standard_run"]) == (
        "paraphrase", 2, 1)
    overall = report.suites[0].entries[0].comparison.overall  # type: ignore[union-attr]
    assert suite["runs"][0]["overall"]["pairs"] == overall.pairs
    assert suite["runs"][0]["overall"]["p_value"] == overall.p_value


def test_a_suite_run_without_its_standard_run_is_said_unpaired(runs) -> None:
    report = build_report([load_run(runs["paraphrase"])], floor_baselines=())
    assert report.suites[0].entries[0].standard is None
    notes = " ".join(to_json(report)["footnotes"])
    assert "Not paired: (1)" in notes


def test_a_noise_episode_takes_no_floor_of_exact_perception() -> None:
    record = make_record("seen_attributes_seen_instructions", "pick_place", 0, "success",
                         strategy="random", model="random")
    same = {s: scene_digest(record.model_copy(update={"suite": s}))
            for s in ("table6", "fig2", "clutter", "noise_5mm", "noise_20mm")}
    assert same["table6"] == same["fig2"] == same["clutter"]  # scene and words decide these
    assert len({same["table6"], same["noise_5mm"], same["noise_20mm"]}) == 3


def test_the_noise_plot_draws_success_against_sigma(runs, tmp_path: Path) -> None:
    noise20 = _run(tmp_path, "noise20", "noise_20mm", "m1", lambda n, i: i < 1)
    loaded = [load_run(p) for p in (runs["noise"], runs["standard"], noise20,
                                    runs["paraphrase"])]
    report = build_report(loaded, floor_baselines=())
    points = noise_points(report)
    assert list(points) == ["cot (api_doc) · m1"]
    assert [sigma for sigma, _ in points["cot (api_doc) · m1"]] == [0.0, 10.0, 20.0]
    rates = [c.overall.rate for _, c in points["cot (api_doc) · m1"]]
    assert rates == [0.75, 0.5, 0.25]
    assert noise_plot_png(report).startswith(b"\x89PNG")
    with pytest.raises(CapbenchError, match="needs a run of a noise suite"):
        noise_plot_png(build_report([loaded[1], loaded[3]], floor_baselines=()))


def test_the_terminal_shows_each_suite_table_within_its_width(runs) -> None:
    from capbench.report import to_text

    loaded = [load_run(runs[k]) for k in ("standard", "paraphrase", "noise")]
    report = build_report(loaded, floor_baselines=())
    for width in (80, 200):
        text = to_text(report, width)
        assert max(len(line) for line in text.splitlines()) <= width
        assert "Robustness suite paraphrase" in text and "Robustness suite noise_10mm" in text
        assert "(1) standard" in text and "Δ (3) − (1)" in text


def test_the_html_page_has_each_suite_table(runs) -> None:
    from capbench.report import render_html

    report = build_report([load_run(runs[k]) for k in ("standard", "paraphrase")],
                          floor_baselines=())
    page = render_html(report, imager=None)
    assert "<h2>Robustness suite paraphrase: the instruction in held-out wordings</h2>" in page
    assert "(1) standard" in page and "Δ (2) − (1)" in page

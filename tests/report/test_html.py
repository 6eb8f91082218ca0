"""The HTML page: self-contained, consistent with the tables, and working in a real browser."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from capbench.cli import app
from capbench.report import build_report, load_run, render_html, select_gallery, to_json
from capbench.report.describe import highlight_python
from capbench.report.images import EpisodeImages
from capbench.report.media import png_bytes
from capbench.results.record import EpisodeRecord
from tests.report.conftest import RunFactory
from tests.report.synth import TABLE6_CELLS

CHROMIUM = shutil.which("chromium")


class FakeImager:
    """Flat-colour squares (no after image without a final state); tests need no simulator."""

    def __init__(self) -> None:
        self.calls = 0

    def images(self, record: EpisodeRecord) -> EpisodeImages:
        self.calls += 1
        pixels = np.full((32, 32, 3), (200, 120, 40), dtype=np.uint8)
        after = None if record.final_state is None else png_bytes(255 - pixels)
        return EpisodeImages(before=png_bytes(pixels), after=after)


@pytest.fixture
def runs(make_run: RunFactory) -> list[Path]:
    return [make_run("base", "cap", "scripted/cap", seed=5, p=0.5),
            make_run("other", "cot", "scripted/cot", seed=6, p=0.7)]


def test_highlighter_marks_tokens_and_keeps_text() -> None:
    code = 'if x < 1:  # go\n    say("a<b")\n'
    out = highlight_python(code)
    assert '<span class="c-kw">if</span>' in out and '<span class="c-com"># go</span>' in out
    assert '<span class="c-str">&quot;a&lt;b&quot;</span>' in out
    for broken in (code, 'say("never closed\nx = 1\n', "def f(:\n  ((\n"):
        assert html.unescape(re.sub(r"<[^>]+>", "", highlight_python(broken))) == broken


def test_gallery_covers_every_group_before_repeating(runs: list[Path]) -> None:
    report = build_report([load_run(p) for p in runs])
    groups = {(i, r.split, r.template, r.outcome)
              for i, c in enumerate(report.runs) for r in c.run.records}
    chosen = select_gallery(report, len(groups))
    assert {(i, r.split, r.template, r.outcome) for i, r in chosen} == groups
    assert len(select_gallery(report, 10)) == 10
    assert len(select_gallery(report, 10_000)) == sum(len(c.run.records) for c in report.runs)


def test_page_is_self_contained_and_agrees_with_json(runs: list[Path]) -> None:
    report = build_report([load_run(p) for p in runs])
    imager = FakeImager()
    page = render_html(report, imager=imager, gallery_max=25)
    assert not re.search(r"(src|href)=[\"']?(https?:)?//", page)
    assert page.count('<article class="episode"') == 25 and imager.calls == 25
    shown = select_gallery(report, 25)
    afters = sum(r.final_state is not None for _, r in shown)
    assert page.count("data:image/png;base64,") == 25 + afters + 1  # before, after, the chart
    cells = re.findall(r'<td class="filterable" data-run="(\d)" data-cell="([^"]+)"[^>]*>'
                       r"[\d.]+% \((\d+)/(\d+)\)", page)
    data = to_json(report)
    expected = {(str(i), f"{c['split']}/{c['template']}", str(c["successes"]), str(c["n"]))
                for i, run in enumerate(data["runs"]) for c in run["cells"]}
    assert set(cells) == expected
    assert "{{" not in page
    no_images = render_html(report, imager=None, gallery_max=5)
    assert no_images.count("data:image/png;base64,") == 1


def test_html_cli(runs: list[Path], tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["report", *map(str, runs), "--format", "html"])
    assert result.exit_code == 1 and "--output" in result.output
    out = tmp_path / "page.html"
    result = CliRunner().invoke(app, ["report", *map(str, runs), "--format", "html",
                                      "--no-images", "--output", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text().count('<article class="episode"') == 60


def _chromium(tmp_path: Path, url: str, *extra: str) -> subprocess.CompletedProcess[str]:
    profile = tmp_path / f"profile-{len(list(tmp_path.iterdir()))}"
    command = [CHROMIUM or "chromium", "--headless", "--no-sandbox", "--disable-gpu",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
               "--enable-logging=stderr", "--v=0", *extra, url]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_page_in_headless_chromium(runs: list[Path], tmp_path: Path) -> None:
    report = build_report([load_run(p) for p in runs])
    page_path = tmp_path / "report.html"
    page_path.write_text(render_html(report, imager=FakeImager(), gallery_max=40))
    chosen = select_gallery(report, 40)
    counts = Counter((str(i), f"{r.split}/{r.template}", r.outcome) for i, r in chosen)
    run, cell, outcome = max(counts, key=counts.get)
    cases = {
        "": len(chosen),
        f"&outcome={outcome}": sum(v for k, v in counts.items() if k[2] == outcome),
        f"&run={run}&cell={cell}": sum(v for k, v in counts.items() if k[:2] == (run, cell)),
        f"&run={run}&cell={cell}&outcome={outcome}": counts[(run, cell, outcome)],
        "&kind=wrong_place": sum(r.failure_kind == "wrong_place" for _, r in chosen),
    }
    for query, visible in cases.items():
        done = _chromium(tmp_path, f"{page_path.as_uri()}#selftest{query}", "--dump-dom")
        result = re.search(r'<pre id="selftest-result">([^<]*)</pre>', done.stdout)
        assert result, "the self-test did not run"
        shown = json.loads(html.unescape(result.group(1)))
        assert (shown["visible"], shown["errors"]) == (visible, [])
        console = [line for line in done.stderr.splitlines()
                   if "CONSOLE" in line or "Uncaught" in line]
        assert console == [], console
    shot = tmp_path / "shot.png"
    _chromium(tmp_path, page_path.as_uri(), f"--screenshot={shot}", "--window-size=1400,1000",
              "--hide-scrollbars")
    pixels = np.asarray(Image.open(shot).convert("L"))
    assert pixels.shape == (1000, 1400)
    assert (pixels < 128).mean() > 0.01 and pixels.std() > 20  # text and table lines, not blank


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_the_page_fits_1400_pixels(make_run: RunFactory, tmp_path: Path) -> None:
    """Three runs of one config (labels that hold their directories), costs unknown and
    replayed (the longest cost text), 22 rows: nothing is wider than a 1,400 px window."""
    runs = [make_run("table6_multi_agent_gpt-4o-mini", "multi_agent",
                     "openai/gpt-4o-mini-2024-07-18", seed=i, cost=None, replayed=1,
                     cells=TABLE6_CELLS, per_cell=3).rename(tmp_path / f"results-run-{i}")
            for i in range(3)]
    page_path = tmp_path / "report.html"
    page_path.write_text(render_html(build_report([load_run(p) for p in runs]),
                                     imager=FakeImager(), gallery_max=20))
    done = _chromium(tmp_path, f"{page_path.as_uri()}#selftest", "--dump-dom",
                     "--window-size=1400,1000")
    result = re.search(r'<pre id="selftest-result">([^<]*)</pre>', done.stdout)
    assert result, "the self-test did not run"
    shown = json.loads(html.unescape(result.group(1)))
    assert shown["viewport"] == 1400 and shown["errors"] == []
    assert shown["width"] <= 1400, f"the page is {shown['width']} px wide"

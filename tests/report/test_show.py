"""`capbench show` and the images behind it."""

from __future__ import annotations

import importlib.util
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

import capbench.report
from capbench.cli import app
from capbench.report.images import SimImager
from tests.report.synth import FIG2_CELLS, make_record, write_run
from tests.report.test_html import FakeImager

SPLIT = "unseen_attributes_unseen_instructions"
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    records = [make_record(SPLIT, "line", 0, "success", strategy="cap", model="m"),
               make_record(SPLIT, "line", 1, "llm_error", strategy="cap", model="m")]
    return write_run(tmp_path / "run", records, name="run", strategy="cap", model="m")


def _show(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["show", *args])
    return result.exit_code, " ".join(result.output.split())


def test_show_prints_the_episode(run_dir: Path) -> None:
    code, out = _show(str(run_dir), f"{SPLIT}/line/0")
    assert code == 0, out
    assert "Do line number 0 <now>" in out and "outcome success: checker said success" in out
    assert "put_first_on_second(block, [0.25, -0.25])" in out
    assert "llm_call tabletop_ui: m, 500+40 tokens, $0.0010" in out
    assert "code tabletop_ui: 5 lines, # put the block on the corner" in out
    assert "action put_first_on_second" in out


def test_show_unknown_episode_names_known_ids(run_dir: Path) -> None:
    code, out = _show(str(run_dir), "nope/line/0")
    assert code == 1 and "is not in" in out and f"{SPLIT}/line/0" in out


def test_show_writes_images(run_dir: Path, tmp_path: Path,
                            monkeypatch: pytest.MonkeyPatch) -> None:
    class Closing(FakeImager):
        def __init__(self, image_size: int) -> None:
            super().__init__()

        def close(self) -> None:
            pass

    monkeypatch.setattr(capbench.report, "SimImager", Closing)
    code, out = _show(str(run_dir), f"{SPLIT}/line/0", "--output", str(tmp_path / "img"))
    assert code == 0, out
    for name in ("before", "after"):
        assert Image.open(tmp_path / "img" / f"{SPLIT}__line__0_{name}.png").size == (32, 32)
    code, out = _show(str(run_dir), f"{SPLIT}/line/1", "--output", str(tmp_path / "img2"))
    assert code == 0 and "no final state was recorded" in out
    assert [p.name for p in (tmp_path / "img2").iterdir()] == [f"{SPLIT}__line__1_before.png"]


@pytest.mark.skipif(importlib.util.find_spec("capbench.sim") is None,
                    reason="the simulator package is not installed")
def test_sim_imager_renders_the_recorded_states() -> None:
    record = make_record(SPLIT, "line", 0, "success", strategy="cap", model="m")
    moved = [p.model_copy(update={"position": (0.25, -0.25, 0.02)}) if p.name == "red block"
             else p for p in record.final_state or []]
    imager = SimImager(image_size=96)
    try:
        same = imager.images(record)
        changed = imager.images(record.model_copy(update={"final_state": moved}))
    finally:
        imager.close()
    arrays = [np.asarray(Image.open(io.BytesIO(b)).convert("RGB"), dtype=float)
              for b in (same.before, same.after, changed.after)]  # type: ignore[arg-type]
    assert all(a.shape == (96, 2 * 96 + 2, 3) and a.std() > 5 for a in arrays)
    assert np.abs(arrays[0] - arrays[1]).mean() < np.abs(arrays[0] - arrays[2]).mean()
    assert np.abs(arrays[0] - arrays[2]).max() > 100  # the red block left and arrived


def _cli(*args: str, columns: int = 200) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": str(columns), "NO_COLOR": "1",
           "TERM": "dumb"}
    return subprocess.run([sys.executable, "-m", "capbench", *args], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def test_show_without_an_id_lists_every_id_with_its_outcome_in_80_columns(
        tmp_path: Path) -> None:
    outcomes = ["success", "success", "code_error", "success", "timeout", "failure"] * 3
    records = [make_record(split, template, i, outcome, strategy="cap", model="m")
               for split, template in FIG2_CELLS[:3] for i, outcome in enumerate(outcomes)]
    run = write_run(tmp_path / "run", records, name="run", strategy="cap", model="m")
    done = _cli("show", str(run), columns=80)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert all(len(line) <= 80 for line in lines), max(lines, key=len)
    start = next(i for i, line in enumerate(lines) if line.endswith("/N"))
    head, body = " ".join(" ".join(lines[:start]).split()), lines[start:]
    assert len(body) <= 3 * 3, body  # a line per cell and a line or two of its outcomes
    cells: dict[str, str] = {}
    for line in body:
        if not line.startswith("  "):
            prefix = line.removesuffix("N")
        cells[prefix] = f"{cells.get(prefix, '')} {line.strip()}" if line.startswith("  ") else ""
    listed: dict[str, str] = {}
    for prefix, text in cells.items():
        for part in text.strip().split("; "):
            outcome, _, spans = part.partition(" ")
            for span in spans.split(", "):
                first, _, last = span.partition("–")
                for index in range(int(first), int(last or first) + 1):
                    listed[f"{prefix}{index}"] = outcome
    assert listed == {r.id: r.outcome for r in records}
    assert f"capbench show {run} ID" in head


def test_show_says_an_unchecked_episode_was_not_judged(tmp_path: Path) -> None:
    record = make_record(SPLIT, "line", 1, "unchecked", strategy="cap", model="m")
    run = write_run(tmp_path / "run", [record], name="run", strategy="cap", model="m")
    done = _cli("show", str(run), record.id)
    assert done.returncode == 0, done.stderr
    text = " ".join(done.stdout.split())
    assert "outcome unchecked" in text and "not judged: no checker" in text
    assert "strict fail" not in text and "lenient fail" not in text


@pytest.mark.slow
def test_show_and_render_name_an_episodes_pictures_alike(tmp_path: Path) -> None:
    run = tmp_path / "run"
    made = _cli("run", "configs/oracle_table6.yaml", "--limit", "1", "--workers", "1",
                "--output", str(run), "--no-progress")
    assert made.returncode == 0, made.stderr
    episode = "seen_attributes_seen_instructions/pick_place/0"
    for command, folder in ((("show",), "shown"), (("render", "episode"), "rendered")):
        done = _cli(*command, str(run), episode, "-o", str(tmp_path / folder),
                    "--image-size", "48")
        assert done.returncode == 0, done.stderr
    shown = {p.name for p in (tmp_path / "shown").iterdir()}
    rendered = {p.name for p in (tmp_path / "rendered").iterdir()}
    stem = "seen_attributes_seen_instructions__pick_place__0"
    assert shown == {f"{stem}_before.png", f"{stem}_after.png"}
    assert shown <= rendered and rendered - shown == {f"{stem}.gif"}

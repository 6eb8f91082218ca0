"""`capbench show` and the images behind it."""

from __future__ import annotations

import importlib.util
import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

import capbench.report
from capbench.cli import app
from capbench.report.images import SimImager
from report.synth import make_record, write_run
from report.test_html import FakeImager

SPLIT = "unseen_attributes_unseen_instructions"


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
        assert Image.open(tmp_path / "img" / f"{SPLIT}_line_0_{name}.png").size == (32, 32)
    code, out = _show(str(run_dir), f"{SPLIT}/line/1", "--output", str(tmp_path / "img2"))
    assert code == 0 and "no final state was recorded" in out
    assert [p.name for p in (tmp_path / "img2").iterdir()] == [f"{SPLIT}_line_1_before.png"]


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

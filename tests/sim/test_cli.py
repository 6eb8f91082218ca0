"""`capbench render scene` and `capbench bench sim` end to end, with the real simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from capbench.cli import app

runner = CliRunner()


def test_render_scene_writes_pngs_and_a_demo_gif(tmp_path: Path) -> None:
    result = runner.invoke(app, ["render", "scene", "--output", str(tmp_path), "--seed", "4",
                                 "--image-size", "64", "--gif", "--every", "60"])
    assert result.exit_code == 0, result.output
    for name in ("scene", "after"):
        image = np.asarray(Image.open(tmp_path / f"{name}.png"))
        assert image.shape == (64, 2 * 64 + 2, 3)  # top view, a gap, front view
        assert image.std() > 5
    gif = Image.open(tmp_path / "demo.gif")
    assert gif.n_frames > 5
    before = np.asarray(Image.open(tmp_path / "scene.png"), dtype=int)
    after = np.asarray(Image.open(tmp_path / "after.png"), dtype=int)
    assert np.abs(before - after).sum() > 0  # the demo moved something


def test_render_scene_from_a_json_file(tmp_path: Path) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"objects": [
        {"name": "red block", "kind": "block", "color": "red", "x": 0.0, "y": -0.5},
    ]}))
    result = runner.invoke(app, ["render", "scene", "--scene", str(scene), "--output",
                                 str(tmp_path / "out"), "--image-size", "48"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "scene.png").exists()
    assert not (tmp_path / "out" / "demo.gif").exists()


def test_render_scene_draws_an_episode_records_final_state(tmp_path: Path) -> None:
    record = tmp_path / "episode.json"
    record.write_text(json.dumps({
        "scene": [{"name": "red block", "kind": "block", "color": "red", "x": 0.0, "y": -0.5}],
        "final_state": [{"name": "red block", "kind": "block", "position": [0.2, -0.3, 0.02],
                         "orientation": [0.0, 0.0, 0.0, 1.0]}],
    }))
    result = runner.invoke(app, ["render", "scene", "--scene", str(record), "--output",
                                 str(tmp_path), "--image-size", "48"])
    assert result.exit_code == 0, result.output
    before = np.asarray(Image.open(tmp_path / "scene.png"), dtype=int)
    after = np.asarray(Image.open(tmp_path / "final.png"), dtype=int)
    assert np.abs(before - after).sum() > 0


def test_render_scene_reports_bad_input_without_a_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    result = runner.invoke(app, ["render", "scene", "--scene", str(bad), "--output", str(tmp_path)])
    assert result.exit_code == 1
    assert "cannot read scene file" in result.output
    result = runner.invoke(app, ["render", "scene", "--blocks", "9", "--bowls", "3"])
    assert result.exit_code == 1
    assert "objects" in result.output


def test_bench_sim_prints_measured_figures() -> None:
    result = runner.invoke(app, ["bench", "sim", "--tries", "2", "--format", "json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert figures["pick_places"] == 2 and figures["failed"] == 0
    assert figures["raw_steps_per_s"] > 100
    assert 100 < figures["median_steps"] < 3000
    assert figures["median_wall_s"] > 0 and 0.3 < figures["physics_share"] <= 1.0

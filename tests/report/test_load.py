"""Reading run directories: partial, torn, damaged and foreign ones."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from capbench.core.errors import CapbenchError
from capbench.report.load import RunLoadError, load_run
from tests.report.synth import make_record, write_run


def _records(n: int = 3) -> list:
    return [make_record("seen_attributes_seen_instructions", "block_direction_of_bowl", i,
                        "success" if i % 2 == 0 else "failure", strategy="cap", model="m")
            for i in range(n)]


def test_missing_and_empty_directories_are_actionable(tmp_path: Path) -> None:
    with pytest.raises(RunLoadError, match="does not exist; pass the output directory"):
        load_run(tmp_path / "nope")
    with pytest.raises(RunLoadError, match="has no episodes.jsonl"):
        load_run(tmp_path)
    (tmp_path / "episodes.jsonl").write_text("\n")
    with pytest.raises(RunLoadError, match="no finished episode yet"):
        load_run(tmp_path)
    assert issubclass(RunLoadError, CapbenchError)


def test_reads_config_manifest_and_records(tmp_path: Path) -> None:
    run = load_run(write_run(tmp_path / "r", _records(), name="demo", strategy="cap",
                             model="scripted/cap"))
    assert (run.name, run.strategy, run.model, run.backend) == ("demo", "cap", "scripted/cap",
                                                                "scripted")
    assert run.complete and run.state_label == "complete"
    assert len(run.records) == 3 and run.wall_s == 125.0
    assert not run.torn_last_line


def test_torn_last_line_is_skipped(tmp_path: Path) -> None:
    records = _records()
    torn = records[0].model_copy(update={"index": 9, "id": "x/y/9"}).model_dump_json()[:40]
    run = load_run(write_run(tmp_path / "r", records, name="r", strategy="cap", model="m",
                             status="running", planned=10, extra_lines=[torn]))
    assert run.torn_last_line and len(run.records) == 3
    assert not run.complete and run.state_label == "in progress, 3/10 episodes"


def test_damaged_middle_line_and_foreign_version_are_errors(tmp_path: Path) -> None:
    records = _records()
    path = write_run(tmp_path / "r", records, name="r", strategy="cap", model="m")
    lines = (path / "episodes.jsonl").read_text().splitlines()
    (path / "episodes.jsonl").write_text("\n".join([lines[0], "{oops", *lines[1:]]) + "\n")
    with pytest.raises(RunLoadError, match="line 2 of .* is not valid JSON"):
        load_run(path)
    future = json.loads(lines[0]) | {"version": 99}
    (path / "episodes.jsonl").write_text(json.dumps(future) + "\n")
    with pytest.raises(RunLoadError, match="record version 99"):
        load_run(path)


def test_without_manifest_or_config_falls_back_to_records(tmp_path: Path) -> None:
    path = tmp_path / "bare"
    path.mkdir()
    (path / "episodes.jsonl").write_text("\n".join(r.model_dump_json() for r in _records()))
    run = load_run(path)
    assert (run.name, run.strategy, run.model, run.status) == ("bare", "cap", "m", "unknown")
    assert not run.complete and run.state_label == "incomplete, 3 episodes"
    assert run.wall_s is None


def test_an_episode_recorded_twice_is_damage(tmp_path: Path) -> None:
    # The runner never writes an episode twice (--retry-errors rewrites the file first).
    records = _records()
    again = records[1].model_copy(update={"outcome": "success", "success": True})
    path = write_run(tmp_path / "r", [*records, again], name="r", strategy="cap", model="m")
    with pytest.raises(RunLoadError, match=f"records episode {records[1].id} twice"):
        load_run(path)
    run = load_run(write_run(tmp_path / "ok", records, name="r", strategy="cap", model="m"))
    with pytest.raises(RunLoadError, match="is not in"):
        run.record("nope/nope/0")


def test_a_run_stopped_at_budget_says_so(tmp_path: Path) -> None:
    run = load_run(write_run(tmp_path / "r", _records(), name="r", strategy="cap", model="m",
                             status="stopped_at_budget", planned=8))
    assert not run.complete and run.state_label == "stopped at budget, 3/8 episodes"


def test_a_limited_run_is_not_final(tmp_path: Path) -> None:
    path = write_run(tmp_path / "r", _records(), name="r", strategy="cap", model="m")
    manifest = json.loads((path / "manifest.json").read_text())
    (path / "manifest.json").write_text(json.dumps(manifest | {"limit": 3}))
    run = load_run(path)
    assert not run.complete and run.state_label == "limited by --limit 3, 3 episodes"
    (path / "manifest.json").write_text(json.dumps(manifest | {"limit": 50}))
    assert load_run(path).complete  # the limit was above the plan: nothing was cut

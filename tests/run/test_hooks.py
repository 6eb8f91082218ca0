"""The hooks `try` and `chat` add to the machinery of `capbench run`: a live observer of the
trace, an episode that carries on from the scene as it stands, and a run directory for
episodes nobody planned."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import pytest

from capbench.report import load_run
from capbench.results.observe import TraceLog, observing
from capbench.results.record import TraceEvent
from capbench.run.config import parse_config
from capbench.run.episode import EpisodeRunner
from capbench.run.interactive import random_scene
from capbench.run.runner import recording
from capbench.tasks import Cell, build_episode

EPISODE = ("seen_attributes_seen_instructions", "pick_place")


def oracle_config(tmp_path: Path):
    return parse_config({"name": "hooks", "strategy": {"name": "oracle"},
                         "tasks": {"suite": "table6", "episodes_per_cell": 1},
                         "output": {"dir": str(tmp_path / "run")}})


@pytest.fixture
def runner(tmp_path: Path):
    runner = EpisodeRunner(oracle_config(tmp_path), "test")
    yield runner
    runner.close()


def _key(event: TraceEvent) -> str:
    return json.dumps(event.model_dump(), sort_keys=True)


def test_a_trace_log_tells_only_the_observer_current_when_it_was_made() -> None:
    seen: list[TraceEvent] = []
    event = TraceEvent(kind="note", name="x")
    with observing(seen.append):
        watched = TraceLog([event])
    unwatched = TraceLog()
    watched.append(event)
    unwatched.append(event)
    watched.extend([event])
    assert seen == [event, event, event] and unwatched == [event]


def test_the_observer_sees_every_recorded_event_as_it_happens(runner: EpisodeRunner) -> None:
    seen: list[TraceEvent] = []
    record = runner.run(build_episode("table6", 0, Cell(*EPISODE), 0), observer=seen.append)
    assert record.outcome == "success"
    assert Counter(map(_key, seen)) == Counter(map(_key, record.trace))
    assert [e.kind for e in seen] == ["code", "action"]  # the program, then what it did
    assert runner.run(build_episode("table6", 0, Cell(*EPISODE), 1)).trace  # none after


def test_carrying_on_starts_where_the_last_episode_left_the_scene(runner: EpisodeRunner) -> None:
    first = build_episode("table6", 0, Cell(*EPISODE), 0)
    done = runner.run(first)
    again = runner.run(dataclasses.replace(first, goal=None), carry_on=True)
    assert again.start_state == done.final_state
    assert again.outcome == "unchecked" and again.success is False
    steps = sum(e.detail["steps"] for e in again.trace if e.kind == "action")
    assert again.sim_steps == steps  # this episode's own steps, not the session's


def test_a_recording_writes_a_run_that_the_report_reads(runner: EpisodeRunner,
                                                        tmp_path: Path) -> None:
    config = oracle_config(tmp_path)
    with recording(config) as record:
        for index in (0, 1):
            record(runner.run(build_episode("table6", 0, Cell(*EPISODE), index)))
    run = load_run(config.output_dir)
    assert run.status == "complete" and run.complete and len(run.records) == 2
    other = config.model_copy(update={"output": config.output.model_copy(
        update={"dir": tmp_path / "other"})})
    with pytest.raises(KeyboardInterrupt), recording(other) as record:
        record(runner.run(build_episode("table6", 0, Cell(*EPISODE), 0)))
        raise KeyboardInterrupt
    stopped = load_run(tmp_path / "other")
    assert stopped.status == "interrupted" and len(stopped.records) == 1


def test_a_random_scene_holds_what_the_instruction_names_in_the_split_colours() -> None:
    scene = random_scene(1, "seen_attributes_seen_instructions", 3, 2,
                         "put the red block on the blue block")
    assert {"red block", "blue block"} <= set(scene.scene.names("block"))
    assert len(scene.scene.names("block")) == 3 and len(scene.scene.names("bowl")) == 2
    assert {o.color for o in scene.scene.objects} <= {"blue", "red", "green", "orange", "yellow"}
    assert random_scene(1, "seen_attributes_seen_instructions", 3, 2, "").scene == \
        random_scene(1, "seen_attributes_seen_instructions", 3, 2, "").scene


def test_a_session_on_a_suite_episode_judges_only_its_first_fresh_instruction(
        tmp_path: Path) -> None:
    from capbench.report.media import write_replay
    from capbench.run.interactive import InteractiveSession, suite_scene

    config = parse_config({"name": "s", "strategy": {"name": "cap"},
                           "llm": {"backend": "scripted", "model": "scripted"},
                           "tasks": {"suite": "table6", "episodes_per_cell": 1}})
    start = suite_scene(config, "seen_attributes_seen_instructions/stack_all/0")
    records: list = []
    session = InteractiveSession(config, start, records.append)
    try:
        first = session.ask(start.episode.instruction)
        again = session.ask(start.episode.instruction)
        combined = session.replayable()
    finally:
        session.close()
    assert records == [first, again]
    assert first.id == start.episode.id and first.outcome == "success"
    assert again.id == "seen_attributes_seen_instructions/stack_all/2"
    assert again.outcome == "unchecked" and again.start_state == first.final_state
    _, replay = write_replay(combined, tmp_path, "session", 64, 50, "top")
    assert replay.actions == first.actions + again.actions
    assert replay.deviation_m is not None and replay.deviation_m < 1e-6  # the same commands

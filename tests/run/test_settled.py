"""A run settled once (`capbench.run.resolve`): the manifest holds it, workers get only
its episode spec, resume refuses a run that settles differently, old manifests still read."""

from __future__ import annotations

import json
import pickle
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import pytest

from capbench.core.errors import ConfigError, RunError
from capbench.report import load_run
from capbench.results import rundir
from capbench.results.resolved import ResolvedRun
from capbench.run import runner
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeSpec
from capbench.run.executors.worker import WorkerSetup
from capbench.run.resolve import refuse_changed, settle
from tests.run.fakes import FakeRunner, base_config, fake_config

REPO = Path(__file__).resolve().parents[2]


def _cap_config(tmp_path: Path, budget: float | None = 2.0, **options: Any) -> RunConfig:
    return parse_config(base_config(
        tmp_path, strategy={"name": "cap", "options": options},
        llm={"backend": "scripted", "model": "openai/gpt-4o", "max_cost_usd": budget,
             "agent_models": {"parse_obj_name": "openai/gpt-4o-mini"}}))


def test_settling_fills_in_what_the_run_uses(tmp_path: Path) -> None:
    settled = settle(_cap_config(tmp_path, fewshot="turns", max_calls=7)).run
    assert settled.label == "cap (no api_doc, fewshot turns) · openai/gpt-4o"
    assert settled.options["fewshot"] == "turns" and settled.options["max_calls"] == 7
    assert settled.options["fgen_depth"] == 2  # a default, written down
    assert [(m.role, m.model) for m in settled.models] == [
        ("main", "openai/gpt-4o"), ("parse_obj_name", "openai/gpt-4o-mini")]
    assert settled.prompt_dir == str(REPO / "prompts")
    assert (settled.limits.max_calls, settled.limits.max_cost_usd) == (7, pytest.approx(0.2))
    assert (settled.suite, settled.suite_seed, settled.backend) == ("fig2", 0, "scripted")


def test_a_bad_option_stops_the_settling_naming_the_field(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"strategy\.options\.fewshot"):
        settle(_cap_config(tmp_path, fewshot="prose"))
    with pytest.raises(ConfigError, match="prompt folder .* does not exist"):
        settle(_cap_config(tmp_path, prompt_dir=str(tmp_path / "nowhere")))


def test_the_manifest_holds_the_settled_run(tmp_path: Path) -> None:
    summary = runner.run(fake_config(tmp_path), limit=2, progress=False, factory=FakeRunner)
    written = json.loads((summary.directory / rundir.MANIFEST_FILE).read_text())["run"]
    assert written == settle(fake_config(tmp_path)).run.model_dump(mode="json")
    assert written["label"] == "oracle · oracle"
    assert written["options"] == {"time_limit_s": 20.0}
    assert load_run(summary.directory).label == "oracle · oracle"


def _sent_during_a_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[bytes]:
    """Every object the runner sent its workers, pickled as it went over the wire."""
    sent: list[bytes] = []
    original = Connection.send

    def recording(self: Connection, obj: Any) -> None:
        sent.append(pickle.dumps(obj))
        original(self, obj)

    monkeypatch.setattr(Connection, "send", recording)
    runner.run(_cap_config(tmp_path, budget=None), limit=3, progress=False, factory=FakeRunner)
    return sent


def _holds_a_config(data: bytes) -> bool:
    return b"capbench.run.config" in data or b"RunConfig" in data


def test_the_wire_check_sees_a_run_config() -> None:
    """The check could fail: a pickled setup holding the config is caught."""
    config = parse_config(base_config(Path("/tmp")))
    assert _holds_a_config(pickle.dumps(config))
    assert _holds_a_config(pickle.dumps({"setup": [config]}))


def test_workers_receive_the_episode_spec_and_never_the_run_config(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sent = _sent_during_a_run(tmp_path, monkeypatch)
    setups = [pickle.loads(data) for data in sent if b"WorkerSetup" in data]
    assert setups and all(isinstance(s, WorkerSetup) for s in setups)
    assert all(isinstance(s.spec, EpisodeSpec) for s in setups)
    assert setups[0].spec.options["fewshot"] == "script"
    assert not any(_holds_a_config(data) for data in sent)


def test_resume_refuses_a_run_that_settles_differently_now(tmp_path: Path) -> None:
    """A run settled by another capbench (its labels or defaults changed) is refused by
    name, though its config is the same."""
    config = fake_config(tmp_path)
    runner.run(config, limit=1, progress=False, factory=FakeRunner)
    manifest = rundir.read_manifest(config.output_dir)
    assert manifest is not None and manifest.run is not None
    older = manifest.run.model_copy(update={"label": "oracle (v0) · oracle",
                                            "options": {"time_limit_s": 10.0}})
    rundir.write_manifest(config.output_dir, manifest.model_copy(update={"run": older}))
    with pytest.raises(RunError) as info:
        runner.run(config, resume=True, progress=False, factory=FakeRunner)
    message = str(info.value)
    assert "settled differently" in message
    assert "label: 'oracle (v0) · oracle' -> 'oracle · oracle'" in message
    assert "options.time_limit_s: 10.0 -> 20.0" in message


def test_a_raised_budget_is_no_change_of_the_settled_run(tmp_path: Path) -> None:
    """The episode's share of the budget follows `llm.max_cost_usd`, which a resume may
    raise: only that field of the settled run may differ."""
    before = settle(_cap_config(tmp_path)).run
    after = settle(_cap_config(tmp_path, budget=5.0)).run
    assert before.limits.max_cost_usd != after.limits.max_cost_usd
    refuse_changed(tmp_path, before, after)
    with pytest.raises(RunError, match="limits.max_calls: 60 -> 3"):
        refuse_changed(tmp_path, before, after.model_copy(update={
            "limits": after.limits.model_copy(update={"max_calls": 3})}))


def _as_old_manifest(directory: Path) -> None:
    """Rewrite a run's manifest as a capbench before settled runs wrote it (no `run`)."""
    path = directory / rundir.MANIFEST_FILE
    data = json.loads(path.read_text())
    del data["run"]
    path.write_text(json.dumps(data))


def test_an_old_manifest_reads_resumes_and_reports(tmp_path: Path) -> None:
    config = fake_config(tmp_path)
    runner.run(config, limit=2, progress=False, factory=FakeRunner)
    _as_old_manifest(config.output_dir)
    manifest = rundir.read_manifest(config.output_dir)
    assert manifest is not None and manifest.run is None and manifest.done == 2
    assert load_run(config.output_dir).label == "oracle · oracle"  # from the config
    runner.run(config, resume=True, limit=4, progress=False, factory=FakeRunner)
    resumed = rundir.read_manifest(config.output_dir)
    assert resumed is not None and resumed.done == 4
    assert isinstance(resumed.run, ResolvedRun)  # settled from now on

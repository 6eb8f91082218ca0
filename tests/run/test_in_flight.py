"""Several episodes per worker: timeouts spare siblings, outcomes do not depend on in-flight,
and workers start without the provider's key."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from capbench.results import rundir
from capbench.run import runner
from capbench.run.config import parse_config
from capbench.run.episode import plan_episodes
from capbench.run.executors import local
from tests.run.fakes import BEHAVIOUR_VAR, FakeRunner, base_config, behaviour_env, fake_config

PLANTED = "sk-capbench-PLANTED-worker-env-0123456789"


def by_id(directory: Path) -> dict:
    return {r.id: r for r in rundir.read_records(directory / rundir.EPISODES_FILE)[0]}


def test_a_timeout_spares_the_episodes_beside_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # One worker, three slots: the hung episode holds one; the other two run 1 s episodes in
    # pairs (dispatched at about 0, 1 and 2 s), so the third pair is mid-run when the hung
    # episode passes its 2.5 s limit. Killing the worker then would lose that pair.
    raw = base_config(tmp_path, tasks={"episodes_per_cell": 2},
                      execution={"workers": 1, "in_flight": 3, "episode_time_limit_s": 2.5})
    config = parse_config(raw)
    plan = plan_episodes(config)
    hung, slow = plan[0].id, [ep.id for ep in plan[1:]]
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({hung: "hang", **dict.fromkeys(slow,
                                                                                  "slow")}))
    summary = runner.run(config, progress=False, factory=FakeRunner)
    records = by_id(config.output_dir)
    assert len(records) == len(plan) and summary.manifest.status == "complete"
    assert records[hung].outcome == "timeout" and records[hung].worker == "local-0"
    assert all(records[i].outcome != "infra_error" for i in slow)
    assert all(records[i].reason == "fake" for i in slow)  # every sibling ran to its end
    # The pairs running at the deadline finished on the hung episode's worker.
    assert sum(records[i].worker == "local-0" for i in slow) >= 6
    assert summary.stats.wall_s < 60


@pytest.mark.slow
def test_outcomes_do_not_depend_on_workers_or_episodes_in_flight(tmp_path: Path) -> None:
    """cot on the scripted stand-in through the gateway: threads change nothing."""
    outcomes = []
    for workers, in_flight in ((1, 1), (2, 6), (1, 6)):
        raw = base_config(tmp_path / f"w{workers}f{in_flight}",
                          strategy={"name": "cot"},
                          llm={"backend": "scripted", "model": "scripted"},
                          execution={"workers": workers, "in_flight": in_flight})
        config = parse_config(raw)
        runner.run(config, progress=False)
        outcomes.append({i: (r.outcome, r.sim_steps, r.code, r.final_state)
                         for i, r in by_id(config.output_dir).items()})
    assert outcomes[0] == outcomes[1] == outcomes[2] and len(outcomes[0]) == 6
    assert all(outcome == "success" for outcome, *_ in outcomes[0].values())


def live_worker_environ(stop: threading.Event, found: dict[int, bytes]) -> None:
    """Read the environment of each worker this test process starts (its children only: the
    machine may run other capbench runs, and a worker's own children are the sandbox's)."""
    while not stop.wait(0.05):
        for entry in os.listdir("/proc"):
            if not entry.isdigit() or int(entry) in found:
                continue
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) != os.getpid():
                    continue
                if b"capbench.run.executors.worker" in Path(f"/proc/{entry}/cmdline").read_bytes():
                    found[int(entry)] = Path(f"/proc/{entry}/environ").read_bytes()
            except (OSError, ValueError, IndexError):
                continue


@pytest.mark.parametrize("scrubbed", [True, False])
def test_workers_start_without_provider_variables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, scrubbed: bool
) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", PLANTED)
    monkeypatch.setenv("ANTHROPIC_BASE_URL", "https://example.invalid")
    if not scrubbed:  # the attack without the layer: the key is there for the taking
        monkeypatch.setattr(local, "worker_environment", lambda: dict(os.environ))
    config = fake_config(tmp_path, workers=2, episode_time_limit_s=2.0)
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env({plan_episodes(config)[0].id: "hang"}))
    stop, found = threading.Event(), {}
    watcher = threading.Thread(target=live_worker_environ, args=(stop, found))
    watcher.start()
    try:
        runner.run(config, progress=False, factory=FakeRunner)
        time.sleep(0.1)
    finally:
        stop.set()
        watcher.join()
    assert found, "no live worker was seen"
    for environ in found.values():
        names = {entry.split(b"=", 1)[0] for entry in environ.split(b"\0") if entry}
        assert (PLANTED.encode() in environ) is not scrubbed
        assert (b"ANTHROPIC_BASE_URL" in names) is not scrubbed
        assert BEHAVIOUR_VAR.encode() in names and b"PATH" in names


def test_a_held_key_is_timed_from_its_start_not_from_when_it_was_sent(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # One slot and 1 s episodes under a 1.6 s limit: the worker holds the next key while
    # the current one runs, so a deadline counted from sending would expire 0.6 s into it.
    raw = base_config(tmp_path, execution={"workers": 1, "in_flight": 1,
                                           "episode_time_limit_s": 1.6})
    config = parse_config(raw)
    plan = plan_episodes(config)[:4]
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env(dict.fromkeys((ep.id for ep in plan),
                                                                   "slow")))
    summary = runner.run(config, limit=4, progress=False, factory=FakeRunner)
    records = by_id(config.output_dir)
    assert sorted(records) == sorted(ep.id for ep in plan)
    assert {r.outcome for r in records.values()} <= {"success", "failure"}
    assert summary.stats.wall_s >= 4.0  # one at a time: the slot is the only one


def test_slots_add_up_to_the_episodes_in_flight() -> None:
    for workers in range(1, 9):
        for in_flight in range(workers, 70):
            counts = local.slot_counts(workers, in_flight)
            assert sum(counts) == in_flight and len(counts) == workers
            assert max(counts) - min(counts) <= 1


def _workers_on_two_one_slot_workers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, episodes: int, slow: int
) -> tuple[list[str], dict[str, str | None]]:
    """Run the first `episodes` of a plan on two one-slot workers, the first `slow` of
    them 1 s long; the episode ids in plan order, and the worker each one ran on."""
    config = parse_config(base_config(tmp_path, execution={"workers": 2, "in_flight": 2}))
    ids = [ep.id for ep in plan_episodes(config)[:episodes]]
    monkeypatch.setenv(BEHAVIOUR_VAR, behaviour_env(dict.fromkeys(ids[:slow], "slow")))
    runner.run(config, limit=episodes, progress=False, factory=FakeRunner)
    return ids, {id_: r.worker for id_, r in by_id(config.output_dir).items()}


def test_keys_fill_free_slots_everywhere_before_any_worker_holds_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Two 1 s episodes, two one-slot workers: holding the second key on the first worker
    # (its one extra) would run them one after the other.
    _, workers = _workers_on_two_one_slot_workers(tmp_path, monkeypatch, episodes=2, slow=2)
    assert set(workers.values()) == {"local-0", "local-1"}


def test_the_last_wave_never_waits_behind_a_busy_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Two one-slot workers, a 1 s episode then three quick ones. Had the slow episode's
    # worker held one of the quick keys, that key would wait a second while the other
    # worker sat idle.
    ids, workers = _workers_on_two_one_slot_workers(tmp_path, monkeypatch, episodes=4, slow=1)
    slow_worker = workers.pop(ids[0])
    assert slow_worker not in workers.values(), workers

"""Whole runs through the gateway: litellm over HTTP to a fake server started here.

The server (127.0.0.1, in this process) answers each call as the scripted stand-in would,
so `cot` episodes succeed. Workers reach the model only through the runner's gateway.
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
from pathlib import Path
from typing import Any

import pytest

from capbench.llm.base import LLMRequest
from capbench.llm.cassette import Cassette
from capbench.llm.gateway import Budget
from capbench.llm.pricing import Price
from capbench.report.load import load_run
from capbench.results import rundir
from capbench.results.record import EpisodeRecord
from capbench.run import runner
from capbench.run.config import parse_config
from capbench.run.episode import plan_episodes
from tests.llm.fakes import (
    PROBE_DIR_VAR,
    FakeOpenAI,
    ProbingRunner,
    Reply,
    answer_as_scripted_model,
    error_body,
    fake_openai,
)

REPO = Path(__file__).resolve().parents[2]
MODEL = "openai/local-scripted"
PLANTED = "sk-capbench-PLANTED-gateway-0123456789"


def config_for(server: FakeOpenAI, out: Path, **execution: Any) -> dict[str, Any]:
    return {
        "name": "gw",
        "strategy": {"name": "cot"},
        "llm": {"backend": "litellm", "model": MODEL, "api_base": server.api_base,
                "max_tokens": 200, "prices": {MODEL: {"prompt": 1.0, "completion": 1.0}},
                # the run's budget is under test, not an episode's share of it
                "max_episode_cost_usd": 1.0},
        "tasks": {"suite": "fig2", "episodes_per_cell": 1, "seed": 0},
        "execution": {"workers": 1, "episode_time_limit_s": 120, "memory_limit_mb": None,
                      **execution},
        "output": {"dir": str(out)},
    }


def records_of(directory: Path) -> list[EpisodeRecord]:
    records, torn = rundir.read_records(directory / rundir.EPISODES_FILE)
    assert not torn
    return records


def delayed(delay_s: float) -> Any:
    def answer(body: dict[str, Any]) -> Reply:
        reply = answer_as_scripted_model(body)
        return Reply(body=reply.body, delay_s=delay_s)

    return answer


@pytest.mark.slow
def test_budget_stops_the_run_and_a_resume_completes_it_exactly(tmp_path: Path) -> None:
    with fake_openai(answer_as_scripted_model) as server:
        # Reference: the whole plan without a budget, its calls recorded.
        raw = config_for(server, tmp_path / "ref")
        raw["llm"] |= {"cassette": str(tmp_path / "ref.jsonl"), "cassette_mode": "record"}
        runner.run(parse_config(raw), progress=False)
        plan = [ep.id for ep in plan_episodes(parse_config(raw))]
        reference = {r.id: r for r in records_of(tmp_path / "ref")}
        cassette = Cassette(tmp_path / "ref.jsonl")
        cassette.refresh()
        asked = {e.episode_id: LLMRequest.model_validate(e.request)
                 for e in cassette.entries.values()}
        costs = [reference[i].usage.cost_usd or 0.0 for i in plan]
        estimates = [Budget(1.0, {MODEL: Price(1e-6, 1e-6)}).estimate(asked[i]) for i in plan]
        cap = sum(costs[:3]) + 0.5 * costs[3]
        # The first call the budget refuses: spent so far + its estimate passes the cap.
        k = next(n for n in range(len(plan)) if sum(costs[:n]) + estimates[n] > cap)
        assert 0 < k < len(plan)

        out = tmp_path / "run"
        path = tmp_path / "budget.yaml"
        path.write_text(json.dumps(config_for(server, out)), encoding="utf-8")
        served = len(server.received)
        env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
        done = subprocess.run(["capbench", "run", str(path), "--max-cost", repr(cap),
                               "--no-progress", "--no-preflight-call"], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 4, done.stderr
        assert "stopped at budget" in done.stderr
        assert f"capbench resume {out} --max-cost" in " ".join(done.stderr.split())
        stopped = records_of(out)
        judged = [r for r in stopped if r.outcome == "success"]
        assert [r.id for r in judged] == plan[:k]
        # The cut-off episode (and one its worker had already started) is recorded as cut
        # off, with the nothing it spent: out of n, not a failure.
        cut = [r for r in stopped if r not in judged]
        assert [r.id for r in cut] == plan[k:k + len(cut)] and 1 <= len(cut) <= 2
        assert all(r.outcome == "llm_error" and r.failure_kind == "budget"
                   and r.usage.calls == 0 for r in cut)
        assert len(server.received) - served == k  # the refused call never left the gateway
        manifest = rundir.read_manifest(out)
        assert manifest is not None and manifest.status == "stopped_at_budget"
        assert manifest.llm_spent_usd == pytest.approx(sum(costs[:k]))
        assert manifest.done == len(stopped)
        assert manifest.llm_spent_usd <= cap
        assert load_run(out).state_label == (
            f"stopped at budget, {len(stopped)}/{len(plan)} episodes")

        # Resuming with the same budget stops at once; with a larger one it completes.
        again = parse_config(config_for(server, out) | {
            "llm": config_for(server, out)["llm"] | {"max_cost_usd": cap}})
        assert runner.run(again, resume=True, progress=False).manifest.status == \
            "stopped_at_budget"
        larger = parse_config(config_for(server, out) | {
            "llm": config_for(server, out)["llm"] | {"max_cost_usd": 1.0}})
        summary = runner.run(larger, resume=True, progress=False)
    assert summary.manifest.status == "complete"
    final = records_of(out)
    assert sorted(r.id for r in final) == sorted(plan) and len(final) == len(plan)
    assert {r.id: (r.outcome, r.code, r.sim_steps) for r in final} == {
        i: (r.outcome, r.code, r.sim_steps) for i, r in reference.items()}
    assert summary.manifest.llm_spent_usd == pytest.approx(sum(costs))


def most_at_once(starts: list[float], length_s: float) -> int:
    events = sorted([(t, 1) for t in starts] + [(t + length_s, -1) for t in starts])
    level = peak = 0
    for _, step in events:
        level += step
        peak = max(peak, level)
    return peak


@pytest.mark.slow
def test_the_cassette_has_one_writer_under_64_episodes_in_flight(tmp_path: Path) -> None:
    with fake_openai(delayed(2.0)) as server:
        raw = config_for(server, tmp_path / "run", workers=2, in_flight=64)
        raw["tasks"]["episodes_per_cell"] = 11  # 66 episodes, one call each
        raw["llm"] |= {"cassette": str(tmp_path / "c.jsonl"), "cassette_mode": "record"}
        config = parse_config(raw)
        summary = runner.run(config, progress=False)
        starts = [r.at for r in server.received]
    assert most_at_once(starts, 2.0) >= 32  # the calls really were in flight together
    plan = {ep.id for ep in plan_episodes(config)}
    records = records_of(config.output_dir)
    assert summary.manifest.status == "complete" and len(records) == 66
    assert all(r.outcome == "success" for r in records), {r.reason for r in records}
    lines = (tmp_path / "c.jsonl").read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 67  # 66 whole lines, each ending in a newline
    entries = [json.loads(line) for line in lines[:-1]]
    assert len({e["key"] for e in entries}) == 66  # none duplicated
    assert {e["episode_id"] for e in entries} == plan and {e["ordinal"] for e in entries} == {0}
    cassette = Cassette(tmp_path / "c.jsonl")
    cassette.refresh()
    assert cassette.torn_lines == 0 and len(cassette.entries) == 66


@pytest.mark.slow
def test_retries_and_retry_after_happen_in_the_gateway(tmp_path: Path) -> None:
    with fake_openai(answer_as_scripted_model) as server:
        server.script = [
            Reply(status=429, body=error_body("slow down", "rate_limit_error"),
                  headers={"Retry-After": "1"}),
            Reply(status=503, body=error_body("busy", "server_error")),
        ]
        config = parse_config(config_for(server, tmp_path / "run"))
        runner.run(config, limit=1, progress=False)
        arrivals = [r.at for r in server.received]
    (record,) = records_of(config.output_dir)
    assert record.outcome == "success" and record.usage.calls == 1
    assert len(arrivals) == 3
    assert arrivals[1] - arrivals[0] >= 1.0  # the server's Retry-After, honoured
    assert arrivals[2] - arrivals[1] >= 0.5  # backoff of 1 s with jitter down to half


@pytest.mark.slow
def test_the_key_stays_in_the_gateway(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", PLANTED)
    monkeypatch.setenv("OPENAI_ORGANIZATION", "org-capbench-planted")
    monkeypatch.setenv(PROBE_DIR_VAR, str(tmp_path / "probes"))
    (tmp_path / "probes").mkdir()
    seen: dict[int, bytes] = {}
    lock = threading.Lock()

    def answer(body: dict[str, Any]) -> Reply:
        with lock:  # a live worker is waiting on this very call: read its environment
            for pid in worker_pids():
                seen.setdefault(pid, Path(f"/proc/{pid}/environ").read_bytes())
        return answer_as_scripted_model(body)

    with fake_openai(answer) as server:
        raw = config_for(server, tmp_path / "run", workers=2, in_flight=4)
        raw["llm"] |= {"cassette": str(tmp_path / "c.jsonl"), "cassette_mode": "cache"}
        runner.run(parse_config(raw), progress=False, factory=ProbingRunner)
        auth = {r.headers.get("authorization") for r in server.received}
    assert auth == {f"Bearer {PLANTED}"}  # the gateway did use the key
    assert len(seen) == 2
    for environ in seen.values():
        names = {entry.split(b"=", 1)[0] for entry in environ.split(b"\0") if entry}
        assert PLANTED.encode() not in environ
        assert b"OPENAI_API_KEY" not in names and b"OPENAI_ORGANIZATION" not in names
        assert PROBE_DIR_VAR.encode() in names  # the rest of the environment is kept
    probes = [json.loads(p.read_text()) for p in (tmp_path / "probes").iterdir()]
    assert len(probes) == 2 and all(p["modules"] == [] for p in probes)  # no litellm there
    outputs = [*(tmp_path / "run").iterdir(), tmp_path / "c.jsonl"]
    assert all(PLANTED.encode() not in path.read_bytes() for path in outputs)


def worker_pids() -> list[int]:
    """Live capbench worker processes whose parent is this test process."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"capbench.run.executors.worker" in cmdline:
            found.append(int(entry))
    return found

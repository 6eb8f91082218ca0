"""A run against a provider that is down, rejects the key, is slow, or runs out of budget,
through the CLI against a fake OpenAI-compatible server on 127.0.0.1: the circuit breaker,
the preflight's test call, model time left out of the episode limit, and records that
keep what a cut-off episode spent."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pexpect
import pytest

from capbench.bench.fake_provider import ANSWER as NO_MOTION  # noqa: E402
from capbench.results import rundir  # noqa: E402
from capbench.results.record import EpisodeRecord  # noqa: E402
from tests.llm.fakes import (  # noqa: E402
    FakeOpenAI,
    Reply,
    answer_as_scripted_model,
    chat_body,
    error_body,
    fake_openai,
)
from tests.run.fakes import capbench, resume_hint, user_env, write_config

PICK_PLACE = "seen_attributes_seen_instructions/pick_place"
# Resets SIGINT before capbench starts: a test run with `&` would hand it down ignored.
SIGINT_DEFAULT = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                  "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])")


def provider_config(tmp_path: Path, api_base: str, *, strategy: str = "cot",
                    **sections: dict[str, Any]) -> Path:
    raw: dict[str, Any] = {
        "name": "stops", "strategy": {"name": strategy},
        "llm": {"backend": "openai", "model": "openai/fake", "api_base": api_base,
                "max_retries": 0, "timeout_s": 20,
                "prices": {"openai/fake": {"prompt": 100.0, "completion": 100.0}}},
        "tasks": {"suite": "fig2", "episodes_per_cell": 2, "seed": 0},
        "execution": {"workers": 1, "memory_limit_mb": None},
    }
    for section, values in sections.items():
        raw[section] = {**raw[section], **values}
    return write_config(tmp_path / "provider.yaml", raw)


def records(directory: Path) -> list[EpisodeRecord]:
    return rundir.read_records(directory / rundir.EPISODES_FILE)[0]


def manifest(directory: Path) -> dict[str, Any]:
    return json.loads((directory / rundir.MANIFEST_FILE).read_text())


def posts(fake: FakeOpenAI) -> int:
    return sum(r.path.endswith("/chat/completions") for r in fake.received)


def keeps_its_calls(record: EpisodeRecord) -> bool:
    """The record's usage and trace agree on every call it made."""
    calls = [e for e in record.trace if e.kind == "llm_call"]
    return (len(calls) == record.usage.calls
            and sum(e.detail["prompt_tokens"] for e in calls) == record.usage.prompt_tokens
            and sum(e.detail["cost_usd"] for e in calls) == pytest.approx(
                record.usage.cost_usd or 0.0))


def down(body: dict[str, Any]) -> Reply:
    return Reply(500, error_body("upstream is down for maintenance", "server_error"))


def test_a_provider_that_keeps_failing_stops_the_run_with_exit_5(tmp_path: Path) -> None:
    with fake_openai(down) as fake:
        fake.script = [Reply()]  # the preflight's test call still gets through
        directory = tmp_path / "run"
        done = capbench("run", str(provider_config(tmp_path, fake.api_base)), "-o",
                        str(directory), "--no-progress")
        assert done.returncode == 5, done.stderr
        err = " ".join(done.stderr.split())
        assert "upstream is down for maintenance" in err
        assert "5 model calls in a row failed" in err
        assert resume_hint(done.stderr) == ["resume", str(directory), "--retry-errors"]
        failed = records(directory)
        assert posts(fake) == 1 + 5  # the test call, then no call after the breaker opened
        assert len(failed) < 12 and all(r.outcome == "llm_error" for r in failed)
        kinds = [r.failure_kind for r in failed]
        # An episode its worker had already started meets the open breaker at its first call.
        assert kinds[:5] == ["provider"] * 4 + ["circuit_breaker"]
        assert set(kinds[5:]) <= {"circuit_breaker"}
        assert manifest(directory)["status"] == "stopped_by_breaker"

        fake.responder = answer_as_scripted_model  # the provider is back
        again = capbench(*resume_hint(done.stderr), "--no-progress")
        assert again.returncode == 0, again.stderr
        final = records(directory)
        assert len(final) == len({r.id for r in final}) == 12
        assert not [r for r in final if r.outcome == "llm_error"]


def test_a_rejected_key_stops_at_the_first_call(tmp_path: Path) -> None:
    def rejected(body: dict[str, Any]) -> Reply:
        return Reply(401, error_body("Incorrect API key provided: sk-bo***gus"))

    with fake_openai(rejected) as fake:
        config = provider_config(tmp_path, fake.api_base)
        directory = tmp_path / "run"
        preflighted = capbench("run", str(config), "-o", str(directory), "--no-progress")
        assert preflighted.returncode == 2, preflighted.stderr
        assert "rejected the key" in preflighted.stderr
        assert "Incorrect API key" in preflighted.stderr
        assert posts(fake) == 1 and not directory.exists()

        unchecked = capbench("run", str(config), "-o", str(directory), "--no-progress",
                             "--no-preflight-call")
        assert unchecked.returncode == 5, unchecked.stderr
        assert "no test call (--no-preflight-call)" in unchecked.stderr
        assert "rejected the key" in unchecked.stderr
        first, *held = records(directory)
        assert first.failure_kind == "circuit_breaker" and "Incorrect API key" in first.reason
        assert posts(fake) == 2  # one call of the run, and none after it
        assert all(r.failure_kind == "circuit_breaker" and r.usage.calls == 0 for r in held)


def test_a_provider_that_goes_away_after_preflight_trips_the_breaker(tmp_path: Path) -> None:
    fake = FakeOpenAI()

    def answer_then_vanish(body: dict[str, Any]) -> Reply:
        # An episode's call that beats the server's going away finds its connection
        # dropped unanswered; after the stop, connections are refused. Either is a server
        # that could not be reached (a 503 here tripped the breaker on its own message
        # when workers began calling within the 0.3 s).
        if body.get("max_tokens") != 1:
            return Reply(dropped=True)
        threading.Timer(0.3, fake.stop).start()
        return Reply()

    fake.responder = answer_then_vanish
    fake.start()
    directory = tmp_path / "run"
    done = capbench("run", str(provider_config(tmp_path, fake.api_base)), "-o",
                    str(directory), "--no-progress")
    assert done.returncode == 5, done.stderr
    assert "could not reach the server" in " ".join(done.stderr.split())
    assert resume_hint(done.stderr) == ["resume", str(directory), "--retry-errors"]
    kinds = [r.failure_kind for r in records(directory)]
    assert kinds[:5] == ["provider"] * 4 + ["circuit_breaker"] and len(kinds) < 12


def test_a_model_slower_than_the_episode_limit_is_not_a_timeout(tmp_path: Path) -> None:
    # A cot answer that moves nothing: the episode's own time is a fraction of a second,
    # its model call 3 s, twice the episode limit.
    slow = Reply(body=chat_body(NO_MOTION), delay_s=3.0)
    with fake_openai(lambda body: slow) as fake:
        fake.script = [Reply()]  # a quick test call
        config = provider_config(tmp_path, fake.api_base,
                                 tasks={"cells": [PICK_PLACE]},
                                 execution={"episode_time_limit_s": 1.5, "in_flight": 2})
        directory = tmp_path / "slow"
        done = capbench("run", str(config), "-o", str(directory), "--no-progress")
        assert done.returncode == 0, done.stderr
        for record in records(directory):
            assert record.outcome == "failure", record.reason  # judged, not "timeout"
            assert record.failure_kind == "no_action"
            assert record.usage.calls == 1 and record.usage.prompt_tokens > 0
            assert record.timings.llm_s >= 3.0 > 1.5

        fake.script = [Reply()]
        bounded = provider_config(tmp_path, fake.api_base, tasks={"cells": [PICK_PLACE]},
                                  llm={"timeout_s": 1.0})
        cut = tmp_path / "per-call"
        done = capbench("run", str(bounded), "-o", str(cut), "--no-progress")
        assert done.returncode == 3, done.stderr  # the provider's fault, out of n
        for record in records(cut):
            assert record.outcome == "llm_error" and record.failure_kind == "provider"
            assert "timed out" in record.reason


def test_a_budget_stop_records_what_each_cut_off_episode_spent(tmp_path: Path) -> None:
    # multi_agent makes five calls an episode (about $0.07 each at these prices, $2.12 for
    # the six episodes), so a $1.20 budget stops the run in the middle of an episode.
    with fake_openai(answer_as_scripted_model) as fake:
        config = provider_config(
            tmp_path, fake.api_base, strategy="multi_agent",
            tasks={"cells": [PICK_PLACE], "episodes_per_cell": 6},
            llm={"max_cost_usd": 1.2, "max_episode_cost_usd": 100.0,  # no episode's cap
                 "cassette": str(tmp_path / "cache.jsonl"), "cassette_mode": "cache"})
        directory = tmp_path / "budget"
        done = capbench("run", str(config), "-o", str(directory), "--no-progress",
                        "--no-preflight-call")
        assert done.returncode == 4, done.stderr
        assert resume_hint(done.stderr) == ["resume", str(directory), "--max-cost", "2.4"]
        stopped = records(directory)
        cut = [r for r in stopped if r.failure_kind == "budget"]
        assert cut and all(r.outcome == "llm_error" for r in cut)
        assert any(r.usage.calls > 0 for r in cut)  # cut in the middle, not dropped
        assert all(keeps_its_calls(r) for r in stopped)
        spent = manifest(directory)["llm_spent_usd"]
        assert spent == pytest.approx(sum(r.usage.cost_usd for r in stopped))
        assert spent <= 1.2

        # (without the test call, whose cost would count too)
        again = capbench(*resume_hint(done.stderr), "--no-progress", "--no-preflight-call")
        assert again.returncode == 0, again.stderr
        final = records(directory)
        assert len(final) == 6 and all(r.outcome == "success" for r in final)
        assert any(r.usage.replayed_calls for r in final)  # the cut-off calls, from the cache
        # Every call was paid once: new in one invocation, replayed (at its recorded cost)
        # in the episode that reran it.
        assert manifest(directory)["llm_spent_usd"] == pytest.approx(
            sum(r.usage.cost_usd for r in final))


def test_ctrl_c_records_each_episode_in_flight_with_its_calls(tmp_path: Path) -> None:
    def slowish(body: dict[str, Any]) -> Reply:
        return Reply(**{**answer_as_scripted_model(body).__dict__, "delay_s": 0.7})

    with fake_openai(slowish) as fake:
        config = provider_config(tmp_path, fake.api_base, strategy="multi_agent",
                                 tasks={"cells": [PICK_PLACE], "episodes_per_cell": 4},
                                 execution={"in_flight": 2})
        directory = tmp_path / "ctrl-c"
        child = pexpect.spawn(sys.executable, ["-c", SIGINT_DEFAULT, "-m", "capbench", "run",
                                               str(config), "-o", str(directory),
                                               "--no-progress"],
                              env=user_env(COLUMNS="200"), encoding="utf-8", timeout=300)
        deadline = time.monotonic() + 300
        while posts(fake) < 1 + 4:  # the test call, then two answered calls per episode
            assert child.isalive(), child.read()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        child.sendintr()  # the terminal's Ctrl-C, to the whole foreground group
        child.expect(pexpect.EOF)
        output = child.before
        child.close()
        assert child.exitstatus == 130, output
        hint = resume_hint(output)
        assert hint == ["resume", str(directory)]
        cut = [r for r in records(directory) if r.failure_kind == "interrupted"]
        assert cut and all(r.outcome == "infra_error" for r in cut)
        assert any(r.usage.calls >= 1 for r in cut)
        assert all(keeps_its_calls(r) for r in cut)
        assert manifest(directory)["status"] == "interrupted"

        again = capbench(*hint, "--no-progress")
        assert again.returncode == 0, again.stderr
        final = records(directory)
        assert len(final) == 4 and all(r.outcome == "success" for r in final)

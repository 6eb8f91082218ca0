"""The openai backend (a lean OpenAI-compatible client) against a real local HTTP server."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from capbench.core.errors import ConfigError, LLMError, LLMRequestRefused
from capbench.llm import BackendSpec, CachingBackend, build_backend
from capbench.llm.base import CallKey, LLMRequest
from capbench.llm.gateway import GatewayPlan
from capbench.llm.openai_compatible import OpenAICompatibleBackend
from capbench.llm.pricing import Price
from capbench.results.record import EpisodeRecord
from capbench.run import runner
from capbench.run.config import parse_config
from tests.llm.conftest import PLANTED_KEY
from tests.llm.fakes import (
    FakeOpenAI,
    Reply,
    answer_as_scripted_model,
    chat_body,
    error_body,
    fake_openai,
    user_request,
)

REPO = Path(__file__).resolve().parents[2]
KEY = CallKey(episode_id="seen/pick_place/0", ordinal=0)
MODEL = "openai/fake-model"
Factory = Callable[..., OpenAICompatibleBackend]


@pytest.fixture
def make_openai(planted_key: str) -> Factory:
    """OpenAICompatibleBackend factory with millisecond backoffs (and the planted key set)."""

    def make(**overrides: Any) -> OpenAICompatibleBackend:
        settings: dict[str, Any] = {"timeout_s": 5.0, "max_retries": 2, "base_delay_s": 0.001}
        return OpenAICompatibleBackend(**(settings | overrides))

    return make


def ask(server: FakeOpenAI, model: str = MODEL, **params: Any) -> LLMRequest:
    return user_request("Pick up the red block", model=model, api_base=server.api_base, **params)


class ConcurrencyMeter:
    """A responder that holds each request for `hold_s` and notes the most held at once."""

    def __init__(self, hold_s: float) -> None:
        self.hold_s = hold_s
        self.now = 0
        self.peak = 0
        self._lock = threading.Lock()

    def __call__(self, body: dict[str, Any]) -> Reply:
        with self._lock:
            self.now += 1
            self.peak = max(self.peak, self.now)
        time.sleep(self.hold_s)
        with self._lock:
            self.now -= 1
        return Reply(body=chat_body(f"answer to {body['messages'][-1]['content']}"))


def test_an_answer_round_trips_with_usage_and_cost_from_prices(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    server.script = [Reply(body=chat_body("say('done')", prompt_tokens=1000,
                                          completion_tokens=500))]
    backend = make_openai(prices={MODEL: (2.0, 8.0)})
    response = backend.complete(ask(server, seed=7, max_tokens=64, stop=["#"]), KEY)
    assert response.content == "say('done')"
    assert response.finish_reason == "stop" and response.tool_calls == []
    assert response.model == "fake-model"
    assert (response.usage.prompt_tokens, response.usage.completion_tokens) == (1000, 500)
    assert response.cost_usd == pytest.approx((1000 * 2.0 + 500 * 8.0) / 1e6)
    assert response.latency_s > 0 and not response.replayed
    [sent] = server.received
    assert sent.path == "/v1/chat/completions"
    assert sent.headers["authorization"] == f"Bearer {PLANTED_KEY}"
    assert sent.body == {  # the prefix is litellm's spelling, not the server's name
        "model": "fake-model",
        "messages": [{"role": "system", "content": "You write robot code."},
                     {"role": "user", "content": "Pick up the red block"}],
        "temperature": 0.0, "max_tokens": 64, "stop": ["#"], "seed": 7,
    }


def test_an_unpriced_model_has_an_unknown_cost_and_a_bare_name_is_sent_as_it_is(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    response = make_openai().complete(ask(server, model="Qwen/Qwen2.5-Coder-7B-Instruct"), KEY)
    assert response.cost_usd is None  # never litellm's price map: only llm.prices
    assert server.received[0].body["model"] == "Qwen/Qwen2.5-Coder-7B-Instruct"


def test_tool_calls_are_parsed_and_the_tools_sent(server: FakeOpenAI,
                                                  make_openai: Factory) -> None:
    call = {"id": "call_abc", "type": "function",
            "function": {"name": "transfer_to_ObjectParser", "arguments": '{"objects": 3}'}}
    unnamed = {"type": "function", "function": {"name": "execute_code", "arguments": None}}
    server.script = [Reply(body=chat_body(None, tool_calls=[call, unnamed]))]
    tools = [{"type": "function", "function": {"name": "transfer_to_ObjectParser",
                                               "parameters": {"type": "object"}}}]
    response = make_openai().complete(ask(server, tools=tools, tool_choice="auto"), KEY)
    assert response.content is None and response.finish_reason == "tool_calls"
    first, second = response.tool_calls
    assert (first.id, first.name, first.arguments) == (
        "call_abc", "transfer_to_ObjectParser", '{"objects": 3}')
    assert (second.id, second.name, second.arguments) == ("call_1", "execute_code", "{}")
    assert server.received[0].body["tools"] == tools
    assert server.received[0].body["tool_choice"] == "auto"


def test_a_rate_limit_is_retried_after_the_servers_delay(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    server.script = [
        Reply(429, error_body("Rate limit reached", "rate_limit_error"), {"Retry-After": "0.3"}),
        Reply(body=chat_body("ok")),
    ]
    response = make_openai().complete(ask(server), KEY)
    assert response.content == "ok"
    first, second = server.received
    assert second.at - first.at >= 0.3  # Retry-After, not the 1 ms backoff


def test_a_server_error_is_retried(server: FakeOpenAI, make_openai: Factory) -> None:
    server.script = [Reply(500, error_body("internal error", "server_error")), Reply()]
    assert make_openai().complete(ask(server), KEY).content == "hello"
    assert len(server.received) == 2


def test_persistent_server_errors_fail_after_the_retries(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    server.script = [Reply(503, error_body("overloaded", "server_error"))] * 3
    with pytest.raises(LLMError, match=r"'openai/fake-model' at http://127\.0\.0\.1:\d+/v1 "
                                       r"failed after 3 attempts: HTTP 503: overloaded"):
        make_openai(max_retries=2).complete(ask(server), KEY)
    assert len(server.received) == 3


def test_an_authentication_error_is_not_retried_and_never_shows_the_key(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    server.script = [Reply(401, error_body(f"Incorrect API key provided: {PLANTED_KEY}"))]
    with pytest.raises(LLMError) as caught:
        make_openai().complete(ask(server), KEY)
    message = str(caught.value)
    assert f"model 'openai/fake-model' at {server.api_base} failed (not retried)" in message
    assert "authentication failed (HTTP 401); check OPENAI_API_KEY" in message
    assert "Incorrect API key provided" in message  # the server's words
    assert PLANTED_KEY not in message
    assert len(server.received) == 1


@pytest.mark.parametrize(
    ("status", "message", "cause", "refused"),
    [
        (400, "Unrecognized request argument supplied: foo", "HTTP 400: Unrecognized", True),
        (400, "This model's maximum context length is 4096 tokens. However, your messages "
              "resulted in 9000 tokens.", "exceeds the model's context window", True),
        (400, "the request exceeds the available context size, try increasing it",
         "exceeds the model's context window", True),  # llama.cpp's words
        (422, "messages: field required", "HTTP 422", True),
        (404, "The model `nope` does not exist.", "is llm.api_base the server's /v1", False),
        (403, "forbidden", "authentication failed (HTTP 403)", False),
    ],
)
def test_bad_requests_are_not_retried(
    server: FakeOpenAI, make_openai: Factory, status: int, message: str, cause: str,
    refused: bool
) -> None:
    server.script = [Reply(status, error_body(message))]
    with pytest.raises(LLMError, match="not retried") as caught:
        make_openai().complete(ask(server), KEY)
    assert cause in str(caught.value)
    assert isinstance(caught.value, LLMRequestRefused) == refused
    assert len(server.received) == 1


def test_a_hanging_server_times_out_after_the_retries(
    server: FakeOpenAI, make_openai: Factory
) -> None:
    server.script = [Reply(body=chat_body(), delay_s=3.0)] * 2
    started = time.monotonic()
    with pytest.raises(LLMError, match="after 2 attempts: the request timed out"):
        make_openai(timeout_s=0.3, max_retries=1).complete(ask(server), KEY)
    assert time.monotonic() - started < 2.5
    assert len(server.received) == 2


def test_an_unreachable_server_fails_after_the_retries(make_openai: Factory) -> None:
    with socket.socket() as probe:  # a port that nothing listens on once closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    request = user_request("hi", model=MODEL, api_base=f"http://127.0.0.1:{port}/v1")
    with pytest.raises(LLMError, match="after 2 attempts: could not reach the server"):
        make_openai(max_retries=1).complete(request, KEY)


def test_a_missing_key_without_api_base_names_the_variable(
    server: FakeOpenAI, make_openai: Factory, monkeypatch: pytest.MonkeyPatch
) -> None:
    backend = make_openai()
    monkeypatch.delenv("OPENAI_API_KEY")
    with pytest.raises(LLMError, match="'gpt-4o' at https://api.openai.com/v1 needs the "
                                       "environment variable OPENAI_API_KEY"):
        backend.complete(user_request("hi", model="gpt-4o"), KEY)
    # A local server needs no key: the placeholder litellm sends is sent instead.
    assert backend.complete(ask(server), KEY).content == "hello"
    assert server.received[0].headers["authorization"] == "Bearer no-key-required"


def test_a_body_that_is_not_a_completion_is_an_error(server: FakeOpenAI,
                                                     make_openai: Factory) -> None:
    """No `choices` at all is the server's fault; `choices` that are malformed are the
    model's answer (tests/llm/test_unusable.py)."""
    server.script = [Reply(body={"object": "list"}), Reply(body={"model": 5})]
    with pytest.raises(LLMError, match="returned no choices"):
        make_openai().complete(ask(server), KEY)
    with pytest.raises(LLMError, match="not a chat completion"):
        make_openai().complete(ask(server), KEY)


def test_concurrency_is_capped_per_model(make_openai: Factory) -> None:
    meter = ConcurrencyMeter(hold_s=0.2)
    with fake_openai(meter) as server:
        backend = make_openai(max_concurrency=2)
        with ThreadPoolExecutor(8) as pool:
            answers = list(pool.map(lambda i: backend.complete(ask(server), CallKey("e", i)),
                                    range(8)))
    assert len(answers) == 8 and len(server.received) == 8
    assert meter.peak == 2  # never more than the cap, and the cap was reached


def test_64_calls_at_once_share_one_pool(make_openai: Factory) -> None:
    meter = ConcurrencyMeter(hold_s=1.0)
    with fake_openai(meter) as server:
        backend = make_openai(timeout_s=30.0)
        started = time.monotonic()
        with ThreadPoolExecutor(64) as pool:
            answers = list(pool.map(
                lambda i: backend.complete(user_request(f"call {i}", model=MODEL,
                                                        api_base=server.api_base),
                                           CallKey("e", i)),
                range(64)))
        wall_s = time.monotonic() - started
    assert [a.content for a in answers] == [f"answer to call {i}" for i in range(64)]
    assert meter.peak >= 32  # held side by side, not queued behind a small pool
    assert wall_s < 20.0  # serially it would take 64 s


def test_the_backend_preflight_and_budget_never_import_litellm(server: FakeOpenAI) -> None:
    script = (
        "import json, sys\n"
        "from capbench.llm import BackendSpec, build_backend\n"
        "from capbench.llm.base import CallKey, LLMRequest\n"
        "from capbench.llm.gateway import GatewayPlan\n"
        "from capbench.run.preflight import preflight\n"
        f"api_base = {server.api_base!r}\n"
        "spec = BackendSpec(kind='openai', prices={'openai/m': (1.0, 1.0)})\n"
        "preflight(spec, ('openai/m',), api_base, call=True)\n"
        "GatewayPlan(spec, models=('openai/m',), max_cost_usd=1.0).budget()\n"
        "request = LLMRequest(model='openai/m', messages=[{'role': 'user', 'content': 'hi'}],\n"
        "                     api_base=api_base)\n"
        "answer = build_backend(spec).complete(request, CallKey('e', 0))\n"
        "print(json.dumps([answer.content, sorted(m for m in sys.modules\n"
        "                  if m.split('.')[0] == 'litellm')]))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == ["hello", []]
    assert len(server.received) == 2  # the preflight's 1-token call, then the call
    assert server.received[0].body["max_tokens"] == 1


def test_build_backend_wraps_it_in_a_cassette(tmp_path: Path) -> None:
    cached = build_backend(BackendSpec(kind="openai", cassette=tmp_path / "c.jsonl",
                                       cassette_mode="cache"))
    assert isinstance(cached, CachingBackend) and cached.name == "openai"


def test_a_budget_prices_openai_models_from_llm_prices_alone() -> None:
    # litellm's map prices gpt-4o, but the openai backend would record its cost as unknown,
    # so the budget must not count on that price.
    plan = GatewayPlan(BackendSpec(kind="openai"), models=("gpt-4o",), max_cost_usd=1.0)
    with pytest.raises(ConfigError, match=r"openai backend knows no price but llm\.prices.*"
                                          r"'gpt-4o'.*--set 'llm\.prices="):
        plan.budget()
    priced = GatewayPlan(BackendSpec(kind="openai", prices={"gpt-4o": (2.5, 10.0)}),
                         models=("gpt-4o",), max_cost_usd=1.0)
    budget = priced.budget()
    assert budget is not None and budget.prices == {"gpt-4o": Price(2.5e-6, 10e-6)}


def openai_config(out: Path, api_base: str, **llm: Any) -> dict[str, Any]:
    return {
        "name": "openai_run",
        "strategy": {"name": "cot"},
        "llm": {"backend": "openai", "model": "openai/local-scripted", "api_base": api_base,
                "prices": {"openai/local-scripted": {"prompt": 1.0, "completion": 2.0}}, **llm},
        "tasks": {"suite": "fig2", "episodes_per_cell": 1, "seed": 0},
        "execution": {"workers": 1, "in_flight": 2, "episode_time_limit_s": 120,
                      "memory_limit_mb": None},
        "output": {"dir": str(out)},
    }


def records_of(directory: Path) -> list[EpisodeRecord]:
    lines = (directory / "episodes.jsonl").read_text().splitlines()
    return sorted((EpisodeRecord.model_validate_json(line) for line in lines),
                  key=lambda r: r.id)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_cot_run_over_the_openai_backend_records_episodes_then_answers_from_the_cache(
    tmp_path: Path,
) -> None:
    cassette = tmp_path / "cache.jsonl"
    with fake_openai(answer_as_scripted_model) as server:
        raw = openai_config(tmp_path / "live", server.api_base, cassette=str(cassette),
                            cassette_mode="cache")
        path = tmp_path / "config.yaml"
        path.write_text(json.dumps(raw), encoding="utf-8")
        script = (
            "import json, sys\n"
            "from pathlib import Path\n"
            "from capbench.run import runner\n"
            "from capbench.run.config import load_config\n"
            f"summary = runner.run(load_config(Path({str(path)!r})), limit=3, progress=False)\n"
            "print(json.dumps([summary.manifest.status,\n"
            "                  sorted(m for m in sys.modules if m.split('.')[0] == 'litellm')]))\n"
        )
        env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
        done = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=500)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout.splitlines()[-1]) == ["complete", []]  # no litellm
        served = len(server.received)
        again = parse_config(raw | {"output": {"dir": str(tmp_path / "cached")}})
        runner.run(again, limit=3, progress=False)
        assert len(server.received) == served  # every call answered from the cache
    live, cached = records_of(tmp_path / "live"), records_of(tmp_path / "cached")
    assert [r.outcome for r in live] == ["success"] * 3, [r.reason for r in live]
    assert served == sum(r.usage.calls for r in live) == 3  # cot: one call per episode
    assert all(r.model == "openai/local-scripted" for r in live)
    for r in live:
        expected = (r.usage.prompt_tokens * 1.0 + r.usage.completion_tokens * 2.0) / 1e6
        assert r.usage.cost_usd == pytest.approx(expected) and r.usage.cost_usd > 0
        assert r.usage.replayed_calls == 0
    assert [(r.id, r.outcome, r.code) for r in cached] == [(r.id, r.outcome, r.code)
                                                          for r in live]
    assert all(r.usage.replayed_calls == r.usage.calls == 1 for r in cached)
    entries = [json.loads(line) for line in cassette.read_text().splitlines()]
    assert len(entries) == 3 and {e["backend"] for e in entries} == {"openai"}


def test_preflight_stops_a_run_whose_api_base_does_not_answer(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_text(json.dumps(openai_config(tmp_path / "run", "http://127.0.0.1:9/v1")),
                    encoding="utf-8")
    done = subprocess.run([sys.executable, "-m", "capbench", "run", str(path),
                           "--no-progress"], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 2, done.stderr
    assert ("model 'openai/local-scripted': llm.api_base http://127.0.0.1:9/v1 does not "
            "answer") in done.stderr
    assert not (tmp_path / "run").exists()


def test_preflight_without_api_base_needs_the_key(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    raw = openai_config(tmp_path / "run", "unused")
    del raw["llm"]["api_base"]
    config = parse_config(raw)
    with pytest.raises(ConfigError, match="model 'openai/local-scripted' needs OPENAI_API_KEY "
                                          "in the environment.*export OPENAI_API_KEY"):
        runner.run(config, progress=False)
    assert not config.output_dir.exists()


def test_a_dry_run_prices_openai_models_from_llm_prices_alone(tmp_path: Path) -> None:
    from capbench.run.dryrun import estimate

    raw = openai_config(tmp_path / "never", "http://127.0.0.1:9/v1")
    raw["tasks"] |= {"cells": ["seen_attributes_seen_instructions/block_direction_of_bowl"]}
    raw["llm"]["model"] = "openai/gpt-4o"  # litellm's map prices it; the openai run would not
    (unpriced,) = estimate(parse_config(raw)).models
    assert unpriced.calls == 1 and unpriced.prompt_tokens > 500 and unpriced.cost_usd is None
    raw["llm"]["prices"] = {"openai/gpt-4o": {"prompt": 1.0, "completion": 2.0}}
    (priced,) = estimate(parse_config(raw)).models
    assert priced.cost_usd == pytest.approx(
        (round(priced.prompt_tokens) * 1.0 + round(priced.completion_tokens) * 2.0) / 1e6)
    assert not (tmp_path / "never").exists()

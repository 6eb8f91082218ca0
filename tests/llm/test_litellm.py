"""The litellm backend against a real local HTTP server speaking the OpenAI chat API."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

import pytest

from capbench.core.errors import LLMError
from capbench.llm.base import CallKey, LLMRequest
from capbench.llm.litellm_backend import LiteLLMBackend, import_litellm
from tests.llm.fakes import FakeOpenAI, Reply, chat_body, error_body, user_request

KEY = CallKey(episode_id="seen/pick_place/0", ordinal=0)
Factory = Callable[..., LiteLLMBackend]


def ask(server: FakeOpenAI, model: str = "openai/fake-model", **params: object) -> LLMRequest:
    return user_request("Pick up the red block", model=model, api_base=server.api_base, **params)


def test_normal_answer_with_usage(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(body=chat_body("say('done')", prompt_tokens=21, completion_tokens=4))]
    response = make_backend().complete(ask(server, seed=7, max_tokens=64, stop=["#"]), KEY)
    assert response.content == "say('done')"
    assert response.finish_reason == "stop"
    assert response.model == "fake-model"
    assert (response.usage.prompt_tokens, response.usage.completion_tokens) == (21, 4)
    assert response.cost_usd is None  # litellm cannot price it and no table was given
    assert response.latency_s > 0 and not response.replayed
    [sent] = server.received
    assert sent.path == "/v1/chat/completions"
    assert sent.body["model"] == "fake-model"
    assert sent.body["messages"][1] == {"role": "user", "content": "Pick up the red block"}
    assert (sent.body["seed"], sent.body["max_tokens"], sent.body["stop"]) == (7, 64, ["#"])


def test_cost_from_price_table_when_litellm_does_not_know_the_model(
    server: FakeOpenAI, make_backend: Factory
) -> None:
    server.script = [Reply(body=chat_body(prompt_tokens=1000, completion_tokens=500))]
    backend = make_backend(prices={"openai/fake-model": (2.0, 8.0)})
    response = backend.complete(ask(server), KEY)
    assert response.cost_usd == pytest.approx((1000 * 2.0 + 500 * 8.0) / 1e6)


def test_cost_from_litellm_for_a_model_it_prices(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(body=chat_body(model="gpt-4o-mini", prompt_tokens=1000))]
    response = make_backend().complete(ask(server, model="openai/gpt-4o-mini"), KEY)
    litellm = import_litellm()
    prompt_price = litellm.model_cost["gpt-4o-mini"]["input_cost_per_token"]
    completion_price = litellm.model_cost["gpt-4o-mini"]["output_cost_per_token"]
    assert response.cost_usd == pytest.approx(1000 * prompt_price + 7 * completion_price)


def test_tool_calls_are_parsed(server: FakeOpenAI, make_backend: Factory) -> None:
    call = {"id": "call_1", "type": "function",
            "function": {"name": "transfer_to_ObjectParser", "arguments": '{"objects": 3}'}}
    server.script = [Reply(body=chat_body(None, tool_calls=[call]))]
    tools = [{"type": "function", "function": {"name": "transfer_to_ObjectParser",
                                               "parameters": {"type": "object"}}}]
    response = make_backend().complete(ask(server, tools=tools, tool_choice="auto"), KEY)
    assert response.content is None
    assert response.finish_reason == "tool_calls"
    [tool_call] = response.tool_calls
    assert (tool_call.id, tool_call.name) == ("call_1", "transfer_to_ObjectParser")
    assert tool_call.arguments == '{"objects": 3}'
    assert server.received[0].body["tools"] == tools


def test_rate_limit_is_retried_after_the_servers_delay(
    server: FakeOpenAI, make_backend: Factory
) -> None:
    server.script = [
        Reply(429, error_body("Rate limit reached", "rate_limit_error"), {"Retry-After": "0.4"}),
        Reply(body=chat_body("ok")),
    ]
    response = make_backend().complete(ask(server), KEY)
    assert response.content == "ok"
    first, second = server.received
    assert second.at - first.at >= 0.4  # Retry-After, not the 1 ms backoff


def test_server_error_is_retried(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(500, error_body("internal error", "server_error")), Reply()]
    assert make_backend().complete(ask(server), KEY).content == "hello"
    assert len(server.received) == 2


def test_persistent_server_errors_fail_after_the_retries(
    server: FakeOpenAI, make_backend: Factory
) -> None:
    server.script = [Reply(503, error_body("overloaded", "server_error"))] * 3
    with pytest.raises(LLMError, match=r"'openai/fake-model'.* after 3 attempts"):
        make_backend(max_retries=2).complete(ask(server), KEY)
    assert len(server.received) == 3


def test_authentication_error_is_not_retried(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(401, error_body("Incorrect API key provided"))]
    with pytest.raises(LLMError, match=r"'openai/fake-model'.*not retried.*authentication"):
        make_backend().complete(ask(server), KEY)
    assert len(server.received) == 1


@pytest.mark.parametrize(
    ("message", "cause"),
    [
        ("Unrecognized request argument supplied: foo", "HTTP 400"),
        ("This model's maximum context length is 4096 tokens. However, your messages resulted "
         "in 9000 tokens.", "context window"),
    ],
)
def test_bad_requests_are_not_retried(
    server: FakeOpenAI, make_backend: Factory, message: str, cause: str
) -> None:
    server.script = [Reply(400, error_body(message))]
    with pytest.raises(LLMError, match="not retried") as caught:
        make_backend().complete(ask(server), KEY)
    assert cause in str(caught.value)
    assert len(server.received) == 1


def test_a_hanging_server_times_out(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(body=chat_body(), delay_s=3.0)] * 2
    started = time.monotonic()
    with pytest.raises(LLMError, match="after 2 attempts: the request timed out: Request timed"):
        make_backend(timeout_s=0.3, max_retries=1).complete(ask(server), KEY)
    assert time.monotonic() - started < 2.5
    assert len(server.received) == 2


def test_an_unreachable_server_fails_after_the_retries(make_backend: Factory) -> None:
    with socket.socket() as probe:  # a port that nothing listens on once closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    request = user_request("hi", model="openai/fake-model", api_base=f"http://127.0.0.1:{port}/v1")
    with pytest.raises(LLMError, match="after 2 attempts: could not reach the provider"):
        make_backend(max_retries=1).complete(request, KEY)


def test_missing_key_is_reported_without_calling(
    server: FakeOpenAI, make_backend: Factory, monkeypatch: pytest.MonkeyPatch
) -> None:
    backend = make_backend()
    monkeypatch.delenv("OPENAI_API_KEY")
    with pytest.raises(LLMError, match="OPENAI_API_KEY"):
        backend.complete(user_request("hi", model="openai/gpt-4o"), KEY)
    # A local server needs no key: a placeholder is sent instead.
    assert backend.complete(ask(server), KEY).content == "hello"
    assert server.received[0].headers["authorization"] == "Bearer no-key-required"


def test_concurrency_is_capped_per_model(server: FakeOpenAI, make_backend: Factory) -> None:
    server.script = [Reply(body=chat_body(), delay_s=0.3)] * 2
    backend = make_backend(max_concurrency=1)
    threads = [threading.Thread(target=backend.complete, args=(ask(server), KEY))
               for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    first, second = server.received
    assert second.at - first.at >= 0.3  # the second waited for the first to finish

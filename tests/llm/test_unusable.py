"""llm_error means the provider failed: an unusable answer is the model's, in both backends.

Each case goes through real HTTP to the fake server on 127.0.0.1. An answer the model gave
that cannot be used (malformed or empty choices, no message, a tool call a backend cannot
convert) comes back as an `LLMResponse` with `unusable` set and the answer as sent, and
survives the gateway's JSON socket; the session then ends the episode as the policy's
code_error. Transport errors, 5xx and 429 after retries, auth errors, timeouts and bodies
that are no chat completion at all stay `LLMError`.
"""

from __future__ import annotations

import contextlib
import json
import socket
from collections.abc import Callable
from typing import Any

import pytest

from capbench.core.errors import LLMError, PolicyFailure
from capbench.isolation.check import ExecResult
from capbench.llm import gateway_socket
from capbench.llm.base import CallKey, EpisodeLLM, LLMBackend, LLMResponse, ModelSettings
from capbench.llm.litellm_backend import LiteLLMBackend
from capbench.llm.openai_compatible import OpenAICompatibleBackend
from capbench.policy.lmp import LMPFailure, Session
from tests.llm.fakes import FakeOpenAI, Reply, chat_body, error_body, user_request

KEY = CallKey(episode_id="seen/pick_place/0", ordinal=0)
BACKENDS = ("litellm", "openai")


def _call(arguments: Any, name: Any = "parse_objects") -> list[dict[str, Any]]:
    return [{"id": "call_1", "type": "function",
             "function": {"name": name, "arguments": arguments}}]


def _with(**choice: Any) -> dict[str, Any]:
    body = chat_body()
    body["choices"] = choice["choices"]
    return body


UNUSABLE: dict[str, dict[str, Any]] = {
    "arguments_a_list": chat_body(None, tool_calls=_call([1, 2])),
    "arguments_a_number": chat_body(None, tool_calls=_call(5)),
    "name_a_number": chat_body(None, tool_calls=_call("{}", name=3)),
    "tool_calls_a_string": chat_body(None, tool_calls="parse_objects"),  # type: ignore[arg-type]
    "content_a_number": chat_body(5),  # type: ignore[arg-type]
    "content_a_list": chat_body([1]),  # type: ignore[arg-type]
    "no_choices": _with(choices=[]),
    "choices_null": _with(choices=None),
    "choice_a_string": _with(choices=["x"]),
    "message_null": _with(choices=[{"index": 0, "message": None, "finish_reason": "stop"}]),
    "no_message": _with(choices=[{"index": 0, "finish_reason": "stop"}]),
}


@pytest.fixture(params=BACKENDS)
def make(request: pytest.FixtureRequest, planted_key: str) -> Callable[..., LLMBackend]:
    kind = request.param

    def build(**overrides: Any) -> LLMBackend:
        settings: dict[str, Any] = {"timeout_s": 5.0, "max_retries": 1, "base_delay_s": 0.001}
        cls = LiteLLMBackend if kind == "litellm" else OpenAICompatibleBackend
        return cls(**(settings | overrides))

    return build


def ask(server: FakeOpenAI) -> Any:
    return user_request("Pick up the red block", model="openai/fake-model",
                        api_base=server.api_base)


@pytest.mark.parametrize("case", sorted(UNUSABLE))
def test_an_unusable_answer_is_returned_as_the_answer(
        case: str, server: FakeOpenAI, make: Callable[..., LLMBackend]) -> None:
    server.script = [Reply(body=UNUSABLE[case])]
    response = make().complete(ask(server), KEY)
    assert response.unusable, case
    assert response.content, case  # the answer as it was sent, kept for the record
    assert len(server.received) == 1, "an answer is not retried"
    # the gateway's socket carries it as JSON, and it arrives unchanged
    class Fixed:
        name = "fixed"

        def complete(self, request: Any, key: CallKey) -> LLMResponse:
            return response

    reply = gateway_socket.answer(Fixed(), gateway_socket.request_message(ask(server), KEY))
    assert gateway_socket.decode_reply(json.loads(json.dumps(reply))) == response


def test_arguments_that_are_not_json_are_kept_raw(
        server: FakeOpenAI, make: Callable[..., LLMBackend]) -> None:
    """Text arguments are the model's to get wrong: kept as sent, for the policy to refuse."""
    server.script = [Reply(body=chat_body(None, tool_calls=_call("{'objects': [[[")))]
    response = make().complete(ask(server), KEY)
    assert response.unusable is None
    assert response.tool_calls[0].arguments == "{'objects': [[["


def test_a_lone_surrogate_becomes_a_visible_escape(
        server: FakeOpenAI, make: Callable[..., LLMBackend]) -> None:
    server.script = [Reply(raw=b'{"model": "m", "choices": [{"index": 0, "message": '
                               b'{"role": "assistant", "content": "say(\\"\\ud800\\")"}}]}')]
    response = make().complete(ask(server), KEY)
    assert response.content == 'say("\\ud800")'
    response.model_dump_json()  # writable as UTF-8, as records and cassettes are


def _closed_port() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


PROVIDER_FAULTS: dict[str, tuple[list[Reply], str]] = {
    "http_500_after_retries": ([Reply(status=500, body=error_body("boom"))] * 2, "500"),
    "http_429_after_retries": ([Reply(status=429, body=error_body("slow down"))] * 2, "429"),
    "auth": ([Reply(status=401, body=error_body("bad key"))], "authentication"),
    "timeout": ([Reply(delay_s=1.5)] * 2, "timed out"),
    "body_not_json": ([Reply(raw=b"<html>gateway error</html>")] * 2, ""),
    "body_without_choices": ([Reply(body={"object": "list"})] * 2, "choices"),
}


@pytest.mark.parametrize("case", sorted(PROVIDER_FAULTS))
def test_a_provider_fault_stays_an_llm_error(
        case: str, server: FakeOpenAI, make: Callable[..., LLMBackend]) -> None:
    replies, words = PROVIDER_FAULTS[case]
    server.script = list(replies)
    with pytest.raises(LLMError, match=words):
        make(timeout_s=0.5).complete(ask(server), KEY)


def test_an_unreachable_server_stays_an_llm_error(make: Callable[..., LLMBackend]) -> None:
    request = user_request("hi", model="openai/fake-model", api_base=_closed_port())
    with pytest.raises(LLMError):
        make().complete(request, KEY)


class _Unusable:
    name = "unusable"

    def complete(self, request: Any, key: CallKey) -> LLMResponse:
        return LLMResponse(content="[]", model="m", unusable="the answer has no choices")


class _Code:
    """A code runner whose code calls `ask` once (a nested LMP) and catches what it raises."""

    functions: dict[str, Any] = {}

    def __init__(self, session: Session) -> None:
        self.session = session

    def run(self, code: str, **_: Any) -> ExecResult:
        with contextlib.suppress(LMPFailure):  # the model's code catches it
            self.session.ask("parse_obj_name", [{"role": "user", "content": code}])
        return ExecResult("completed")

    def close(self) -> None: ...


def _session() -> Session:
    llm = EpisodeLLM(_Unusable(), "e")
    return Session(llm=llm, settings=ModelSettings(model="m"), code=None)  # type: ignore[arg-type]


def test_the_session_counts_an_unusable_answer_as_the_policy_failure() -> None:
    session = _session()
    with pytest.raises(PolicyFailure) as ended:
        session.ask("tabletop_ui", [{"role": "user", "content": "go"}])
    assert ended.value.status == "code_error"
    assert "cannot be used: the answer has no choices" in ended.value.reason
    assert ended.value.trace[0].detail["unusable"] == "the answer has no choices"
    assert ended.value.trace[0].detail["content"] == "[]"


def test_an_unusable_answer_in_running_code_counts_even_if_caught() -> None:
    session = _session()
    session.code = _Code(session)  # type: ignore[assignment]
    result = session.run_code("tabletop_ui", "x = parse_obj_name('a', '')\n", names=())
    assert result.status == "completed"
    verdict = session.policy_result("x = 1\n", result)
    assert verdict.status == "code_error"
    assert "cannot be used" in (verdict.error or "")

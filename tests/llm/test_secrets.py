"""API keys never reach an error, a log, a cassette or the console (a planted key is grepped)."""

from __future__ import annotations

import logging
import traceback
from collections.abc import Callable
from pathlib import Path

import pytest

from capbench.core.errors import LLMError
from capbench.llm.base import CallKey
from capbench.llm.cassette import RecordingBackend
from capbench.llm.litellm_backend import LiteLLMBackend
from capbench.llm.secrets import MASK, redact
from tests.llm.fakes import FakeOpenAI, Reply, chat_body, error_body, user_request


def test_redact_masks_env_secrets_key_shapes_and_bearer_tokens(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("MY_PROVIDER_TOKEN", "tok-abcdefgh-12345")
    monkeypatch.setenv("TOKENIZERS_PARALLELISM", "false")  # too short to be a secret
    text = redact(
        "env tok-abcdefgh-12345, shaped sk-ant-api03-abcdefghijkl, "
        "header 'Authorization: Bearer xyz.123', flag false"
    )
    assert text == f"env {MASK}, shaped {MASK}, header 'Authorization: Bearer {MASK}', flag false"
    url = redact("at https://me:pa55@proxy.example/v1?alt=json&key=AbC123 failed")
    assert url == f"at https://{MASK}@proxy.example/v1?alt=json&key={MASK} failed"


def test_planted_key_is_never_written(
    server: FakeOpenAI,
    make_backend: Callable[..., LiteLLMBackend],
    planted_key: str,
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
    capfd: pytest.CaptureFixture[str],
) -> None:
    caplog.set_level(logging.DEBUG)
    echoed = f"Incorrect API key provided: {planted_key}"
    server.script = [
        Reply(429, error_body(f"Slow down, {planted_key}", "rate_limit_error")),
        Reply(body=chat_body("ok")),
        Reply(401, error_body(echoed)),
    ]
    cassette = tmp_path / "run.jsonl"
    backend = RecordingBackend(make_backend(), cassette)
    request = user_request(
        "Pick up the red block", model="openai/fake-model", api_base=server.api_base
    )
    backend.complete(request, CallKey("ep", 0))
    with pytest.raises(LLMError) as caught:
        backend.complete(request, CallKey("ep", 1))

    assert server.received[0].headers["authorization"] == f"Bearer {planted_key}"  # it was used
    captured = capfd.readouterr()
    written = {
        "error": str(caught.value),
        "traceback": "".join(traceback.format_exception(caught.value)),
        "cassette": cassette.read_text(),
        "logs": caplog.text,
        "stdout": captured.out,
        "stderr": captured.err,
    }
    assert "Incorrect API key provided" in written["error"]
    assert "retrying" in written["logs"]
    leaks = [where for where, text in written.items() if planted_key in text]
    assert leaks == []

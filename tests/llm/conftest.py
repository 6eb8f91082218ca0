"""Fixtures for the LLM tests: the fake OpenAI server and fast-retrying litellm backends."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from capbench.llm.litellm_backend import LiteLLMBackend
from tests.llm.fakes import FakeOpenAI, fake_openai

PLANTED_KEY = "sk-capbench-PLANTED-0123456789abcdef"


@pytest.fixture
def server() -> Iterator[FakeOpenAI]:
    with fake_openai() as fake:
        yield fake


@pytest.fixture
def planted_key(monkeypatch: pytest.MonkeyPatch) -> str:
    """A fake API key in the environment, where litellm picks it up."""
    monkeypatch.setenv("OPENAI_API_KEY", PLANTED_KEY)
    return PLANTED_KEY


@pytest.fixture
def make_backend(tmp_path: Path, planted_key: str) -> Callable[..., LiteLLMBackend]:
    """LiteLLMBackend factory with millisecond backoffs."""

    def make(**overrides: Any) -> LiteLLMBackend:
        settings: dict[str, Any] = {
            "timeout_s": 5.0,
            "max_retries": 2,
            "base_delay_s": 0.001,
        }
        settings.update(overrides)
        return LiteLLMBackend(**settings)

    return make

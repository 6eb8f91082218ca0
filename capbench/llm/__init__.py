"""LLM backends: one interface, `LLMRequest` -> `LLMResponse` (docs/architecture.md).

`build_backend` turns a `BackendSpec` into a backend: litellm (any provider), openai (a
lean client for OpenAI-compatible servers), the scripted stand-in (`capbench.standin`),
strict replay from a cassette, or a kind registered at run time with `register_backend`,
optionally wrapped to record or cache. Each kind is declared once, in `BACKENDS`, by where
its factory lives; its module is imported when the first backend of that kind is built.
This package imports only its own modules and `capbench.core`; nothing here imports
litellm, which the litellm backend does on its first call, nor httpx, which the openai
backend's module imports when one is built.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from capbench.llm.base import (
        BackendSpec,
        CallKey,
        CallLog,
        EpisodeLLM,
        LLMBackend,
        LLMRequest,
        LLMResponse,
        ModelSettings,
        ToolCall,
        Usage,
    )
    from capbench.llm.cassette import (
        CASSETTE_VERSION,
        CachingBackend,
        Cassette,
        CassetteEntry,
        RecordingBackend,
        ReplayBackend,
        cassette_key,
    )
    from capbench.llm.litellm_backend import LiteLLMBackend
    from capbench.llm.retry import RetryPolicy

# Each name this package gives -> the module that defines it, imported on first use: a
# process that needs one light module here (a run's `capbench.llm.secrets`, before its
# first worker starts) does not import pydantic and the cassettes with it.
_LAZY = {
    **dict.fromkeys(("BackendSpec", "CallKey", "CallLog", "EpisodeLLM", "LLMBackend",
                     "LLMRequest", "LLMResponse", "ModelSettings", "ToolCall", "Usage"),
                    "capbench.llm.base"),
    **dict.fromkeys(("CASSETTE_VERSION", "CachingBackend", "Cassette", "CassetteEntry",
                     "RecordingBackend", "ReplayBackend", "cassette_key",
                     "check_cassette_rules"), "capbench.llm.cassette"),
    "LiteLLMBackend": "capbench.llm.litellm_backend",
    "RetryPolicy": "capbench.llm.retry",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "CASSETTE_VERSION",
    "BackendSpec",
    "CachingBackend",
    "CallKey",
    "CallLog",
    "Cassette",
    "CassetteEntry",
    "EpisodeLLM",
    "LLMBackend",
    "LLMRequest",
    "LLMResponse",
    "LiteLLMBackend",
    "ModelSettings",
    "RecordingBackend",
    "ReplayBackend",
    "RetryPolicy",
    "ToolCall",
    "Usage",
    "BACKENDS",
    "build_backend",
    "cassette_key",
    "register_backend",
]

BackendFactory = Callable[["BackendSpec"], "LLMBackend"]
# The one registration of each backend kind that builds a model: where its factory lives,
# imported when a backend of that kind is first built (so no import order matters and the
# scripted stand-in, which lives above the strategies, is named here, not imported).
# `replay` is not among them: it answers only from a cassette (`build_backend`).
BACKENDS: dict[str, str] = {
    "litellm": "capbench.llm.litellm_backend:from_spec",
    "openai": "capbench.llm.openai_compatible:from_spec",
    "scripted": "capbench.standin:from_spec",
}
# Kinds registered at run time (`register_backend`): a backend of one's own, or a test's.
_FACTORIES: dict[str, BackendFactory] = {}


def register_backend(kind: str, factory: BackendFactory) -> None:
    """Let `build_backend` build backends of `kind` (replacing a declared or earlier one)."""
    _FACTORIES[kind] = factory


def build_backend(spec: BackendSpec) -> LLMBackend:
    """The backend `spec` describes; raises `ConfigError` for a contradictory spec."""
    from capbench.llm.cassette import (
        CachingBackend,
        RecordingBackend,
        ReplayBackend,
        check_cassette_rules,
    )

    check_cassette_rules(spec.kind, spec.cassette, spec.cassette_mode)
    if spec.kind == "replay":
        assert spec.cassette is not None  # checked above
        return ReplayBackend(spec.cassette)
    inner = _factory(spec.kind)(spec)
    if spec.cassette_mode is None or spec.cassette is None:
        return inner
    if spec.cassette_mode == "record":
        return RecordingBackend(inner, spec.cassette)
    return CachingBackend(inner, spec.cassette)


def _factory(kind: str) -> BackendFactory:
    if kind in _FACTORIES:
        return _FACTORIES[kind]
    if kind not in BACKENDS:
        from capbench.core.errors import ConfigError

        known = ", ".join(sorted({"replay", *BACKENDS, *_FACTORIES}))
        raise ConfigError(f"llm.backend: unknown backend kind {kind!r}; choose one of {known}")
    module, _, name = BACKENDS[kind].partition(":")
    factory: BackendFactory = getattr(importlib.import_module(module), name)
    return factory

"""LLM backends: one interface, `LLMRequest` -> `LLMResponse` (docs/architecture.md).

`build_backend` turns a `BackendSpec` into a backend: litellm (any provider), openai (a
lean client for OpenAI-compatible servers), strict replay from a cassette, or any kind a
higher layer registered with `register_backend` (the scripted stand-in of
`capbench.standin` is one), optionally wrapped to record or cache. This package imports
only its own modules and `capbench.core.errors`; nothing here imports litellm, which the
litellm backend does on its first call, nor httpx, which the openai backend's module
imports when one is built.
"""

from __future__ import annotations

from collections.abc import Callable

from capbench.core.errors import ConfigError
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
    check_cassette_rules,
)
from capbench.llm.litellm_backend import LiteLLMBackend
from capbench.llm.retry import RetryPolicy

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
    "build_backend",
    "cassette_key",
    "register_backend",
]

BackendFactory = Callable[[BackendSpec], LLMBackend]
# kind -> factory of the model backend, for kinds beyond litellm (filled by higher layers).
_FACTORIES: dict[str, BackendFactory] = {}


def register_backend(kind: str, factory: BackendFactory) -> None:
    """Let `build_backend` build backends of `kind` (a later registration replaces one)."""
    _FACTORIES[kind] = factory


def build_backend(spec: BackendSpec) -> LLMBackend:
    """The backend `spec` describes; raises `ConfigError` for a contradictory spec."""
    check_cassette_rules(spec.kind, spec.cassette, spec.cassette_mode)
    if spec.kind == "replay":
        assert spec.cassette is not None  # checked above
        return ReplayBackend(spec.cassette)
    inner = _model_backend(spec)
    if spec.cassette_mode is None or spec.cassette is None:
        return inner
    if spec.cassette_mode == "record":
        return RecordingBackend(inner, spec.cassette)
    return CachingBackend(inner, spec.cassette)


def _model_backend(spec: BackendSpec) -> LLMBackend:
    if spec.kind in _FACTORIES:
        return _FACTORIES[spec.kind](spec)
    if spec.kind == "litellm":
        return LiteLLMBackend(timeout_s=spec.timeout_s, max_retries=spec.max_retries,
                              max_concurrency=spec.max_concurrency, prices=spec.prices)
    if spec.kind == "openai":
        from capbench.llm.openai_compatible import OpenAICompatibleBackend

        return OpenAICompatibleBackend(timeout_s=spec.timeout_s, max_retries=spec.max_retries,
                                       max_concurrency=spec.max_concurrency, prices=spec.prices)
    known = ", ".join(sorted({"litellm", "openai", "replay", *_FACTORIES}))
    raise ConfigError(
        f"backend kind {spec.kind!r} is not registered in this process (known: {known}); "
        "the scripted stand-in needs capbench.standin.register() before build_backend"
    )

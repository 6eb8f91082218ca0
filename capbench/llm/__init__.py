"""LLM backends: one interface, `LLMRequest` -> `LLMResponse` (docs/architecture.md).

`build_backend` turns a `BackendSpec` into a backend: litellm (any provider), strict
replay from a cassette, or any kind a higher layer registered with `register_backend`
(the scripted stand-in of `capbench.standin` is one), optionally wrapped to record or
cache. This package imports only its own modules and `capbench.errors`; nothing here
imports litellm, which the litellm backend does on its first call.
"""

from __future__ import annotations

from collections.abc import Callable

from capbench.errors import ConfigError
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
    if spec.kind == "replay":
        if spec.cassette is None:
            raise ConfigError("backend 'replay' needs a cassette path (backend.cassette)")
        if spec.cassette_mode is not None:
            raise ConfigError(
                f"backend 'replay' only reads its cassette; drop cassette_mode "
                f"{spec.cassette_mode!r} (record and cache apply to litellm and scripted)"
            )
        return ReplayBackend(spec.cassette)
    inner = _model_backend(spec)
    if spec.cassette_mode is None:
        if spec.cassette is not None:
            raise ConfigError(
                f"backend cassette {spec.cassette} is set but cassette_mode is not; "
                "choose 'record' or 'cache' (or kind 'replay' to answer from it)"
            )
        return inner
    if spec.cassette is None:
        raise ConfigError(f"cassette_mode {spec.cassette_mode!r} needs a cassette path")
    if spec.cassette_mode == "record":
        return RecordingBackend(inner, spec.cassette)
    return CachingBackend(inner, spec.cassette)


def _model_backend(spec: BackendSpec) -> LLMBackend:
    if spec.kind in _FACTORIES:
        return _FACTORIES[spec.kind](spec)
    if spec.kind != "litellm":
        known = ", ".join(sorted({"litellm", "replay", *_FACTORIES}))
        raise ConfigError(
            f"backend kind {spec.kind!r} is not registered in this process (known: {known}); "
            "the scripted stand-in needs capbench.standin.register() before build_backend"
        )
    return LiteLLMBackend(
        timeout_s=spec.timeout_s,
        max_retries=spec.max_retries,
        max_concurrency=spec.max_concurrency,
        prices=spec.prices,
    )

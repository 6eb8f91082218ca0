"""LLM backends (DESIGN.md §6): one interface, `LLMRequest` -> `LLMResponse`.

`build_backend` turns a `BackendSpec` into a backend: litellm (any provider), the scripted
stand-in, or strict replay from a cassette, optionally wrapped to record or cache. Nothing
here imports litellm; the litellm backend does so on its first call.
"""

from __future__ import annotations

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
]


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
    if spec.kind == "scripted":
        from capbench.llm.scripted import ScriptedBackend  # its task knowledge is heavy

        return ScriptedBackend()
    return LiteLLMBackend(
        timeout_s=spec.timeout_s,
        max_retries=spec.max_retries,
        max_concurrency=spec.max_concurrency,
        prices=spec.prices,
    )

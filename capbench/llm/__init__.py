"""LLM backends (docs/architecture.md): one interface, `LLMRequest` -> `LLMResponse`.

`build_backend` turns a `BackendSpec` into a backend: litellm (any provider), the scripted
stand-in, or strict replay from a cassette, optionally wrapped to record or cache. Nothing
here imports litellm; the litellm backend does so on its first call.
"""

from __future__ import annotations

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
]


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
    if spec.kind == "scripted":
        from capbench.llm.scripted import ScriptedBackend  # its task knowledge is heavy

        return ScriptedBackend()
    return LiteLLMBackend(
        timeout_s=spec.timeout_s,
        max_retries=spec.max_retries,
        max_concurrency=spec.max_concurrency,
        prices=spec.prices,
    )

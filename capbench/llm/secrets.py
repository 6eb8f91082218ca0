"""Keep API keys out of everything capbench writes: errors, logs, cassettes, records.

Provider errors often echo the request, headers or key back; every message that leaves the
LLM layer passes through `redact`, which masks the values of secret-looking environment
variables and strings shaped like well-known provider keys. It also cuts the base64 text
of images (a provider may quote a request's image back): an image's bytes go to the
provider and nowhere else (docs/observation.md).
"""

from __future__ import annotations

import os
import re

MASK = "***"

# Environment variable names whose values are treated as secrets.
_SECRET_NAME = re.compile(r"KEY|TOKEN|SECRET|PASSWORD|CREDENTIAL", re.IGNORECASE)
# Values this short are too common to mask safely ("true", "1", ...).
_MIN_SECRET_LEN = 8
# Key shapes of common providers (OpenAI, Anthropic, Google, Hugging Face, Groq, xAI, AWS).
_KEY_SHAPES = re.compile(
    r"\b(?:sk-[A-Za-z0-9_\-]{8,}|AIza[A-Za-z0-9_\-]{20,}|hf_[A-Za-z0-9]{20,}"
    r"|gsk_[A-Za-z0-9]{20,}|xai-[A-Za-z0-9]{20,}|AKIA[A-Z0-9]{16})"
)
# Credentials in headers and URLs: "Bearer <token>", "https://user:pass@host", "?key=...".
_CREDENTIAL_SPOTS = (
    re.compile(r"(Bearer\s+)[^\s'\",]+", re.IGNORECASE),
    re.compile(r"(://)[^/@\s]+(?=@)"),
    re.compile(r"([?&](?:api[_-]?)?key=)[^&\s'\"]+", re.IGNORECASE),
)


# An image's base64 data URL, as a provider may quote it back in an error.
_IMAGE_DATA = re.compile(r"(data:image/[\w.+-]+;base64,)[A-Za-z0-9+/=]{16,}")


def _image_left_out(found: re.Match[str]) -> str:
    return f"{found.group(1)}[{len(found.group(0)) - len(found.group(1))} characters left out]"


def secret_values() -> list[str]:
    """Values of secret-looking environment variables, longest first (so masks nest)."""
    values = {
        value
        for name, value in os.environ.items()
        if _SECRET_NAME.search(name) and len(value) >= _MIN_SECRET_LEN
    }
    return sorted(values, key=len, reverse=True)


def redact(text: str) -> str:
    """`text` with every known secret, key-shaped string and credential in a URL masked,
    and the base64 text of any image left out."""
    for value in secret_values():
        text = text.replace(value, MASK)
    for spot in _CREDENTIAL_SPOTS:
        text = spot.sub(rf"\g<1>{MASK}", text)
    text = _IMAGE_DATA.sub(_image_left_out, text)
    return _KEY_SHAPES.sub(MASK, text)


# Variables that configure a provider (its endpoint, organisation, region, ...) even when
# their names do not look secret. A worker needs none of them: the gateway makes every call.
_PROVIDER_PREFIXES = (
    "OPENAI_", "ANTHROPIC_", "AZURE_", "AWS_", "GEMINI_", "GOOGLE_", "VERTEX", "COHERE_",
    "MISTRAL_", "GROQ_", "TOGETHER", "HF_", "HUGGINGFACE", "XAI_", "DEEPSEEK_", "OPENROUTER_",
    "REPLICATE_", "LITELLM_", "OLLAMA_", "FIREWORKS_", "PERPLEXITY", "VOYAGE_", "NVIDIA_",
    "DATABRICKS_", "WATSONX_", "CEREBRAS_", "SAMBANOVA_", "AI21_", "NLP_CLOUD",
)


def is_provider_variable(name: str) -> bool:
    """True for a variable a worker must not inherit: a secret or a provider's setting."""
    upper = name.upper()
    return bool(_SECRET_NAME.search(upper)) or upper.startswith(_PROVIDER_PREFIXES)


def worker_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """`environ` (default: this process's) without secrets or provider settings."""
    source = os.environ if environ is None else environ
    return {name: value for name, value in source.items() if not is_provider_variable(name)}

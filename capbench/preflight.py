"""Before any episode starts: can every model of the run be reached?

Each model needs a key in the environment for its provider (for the openai backend,
`OPENAI_API_KEY`), or an `api_base` that answers. Without this check a run without
`OPENAI_API_KEY` would start every episode and end each one as `llm_error`. A failure is
a `ConfigError` (exit 2) that names the model, the variable and the fix. `scripted` and
`replay` need nothing; neither does a model whose every call the cassette could answer,
but preflight cannot know that in advance, so a `cache` run needs its key too.
"""

from __future__ import annotations

import os
import urllib.error
import urllib.request

from capbench.errors import ConfigError
from capbench.llm.base import PROVIDER_KINDS

_PROBE_TIMEOUT_S = 5.0


def preflight(backend: str, models: tuple[str, ...], api_base: str | None) -> None:
    """Raise `ConfigError` for the first of `models` the run could not reach."""
    if backend not in PROVIDER_KINDS:
        return
    for model in models:
        if api_base is not None:
            _probe(model, api_base)
        else:
            _need_key(model, _missing_keys(backend, model))


def _missing_keys(backend: str, model: str) -> list[str]:
    """The key variables `model` lacks. For the openai backend, without importing litellm:
    avoiding it in the runner process is that backend's point."""
    if backend == "openai":
        from capbench.llm.openai_compatible import API_KEY_VARIABLE

        return [] if os.environ.get(API_KEY_VARIABLE) else [API_KEY_VARIABLE]
    from capbench.llm.litellm_backend import import_litellm, missing_keys

    return missing_keys(import_litellm(), model)


def _need_key(model: str, missing: list[str]) -> None:
    if missing:
        names = " and ".join(missing)
        raise ConfigError(
            f"model {model!r} needs {names} in the environment, and it is not set: "
            f"export {missing[0]}=... (or point llm.api_base at an OpenAI-compatible server, "
            "or use llm.backend: replay with a recorded cassette)"
        )


def _probe(model: str, api_base: str) -> None:
    """Any HTTP answer from the server will do (even 401 or 404): it is up."""
    url = api_base.rstrip("/") + "/models"
    try:
        with urllib.request.urlopen(url, timeout=_PROBE_TIMEOUT_S):  # noqa: S310 (user's URL)
            return
    except urllib.error.HTTPError:
        return
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        raise ConfigError(
            f"model {model!r}: llm.api_base {api_base} does not answer ({reason}); start the "
            "server, or fix llm.api_base"
        ) from None

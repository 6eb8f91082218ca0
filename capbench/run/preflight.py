"""Before any episode starts: can every model of the run be reached?

Each model needs a key in the environment for its provider (for the openai backend,
`OPENAI_API_KEY`), or an `api_base` that answers. Without this check a run without
`OPENAI_API_KEY` would start every episode and end each one as `llm_error`. Then, when
asked (`capbench run` asks unless `--no-preflight-call`), one real call per model with
`max_tokens=1`: a wrong key or a provider that is down shows here, in one line, instead of
in every episode. That call bypasses the cassette and its cost is added to what the run
spent. A failure is a `ConfigError` (exit 2) that names the model, the cause and the
fix. `scripted` and `replay` need nothing and call nothing; neither does a model whose
every call the cassette could answer, but preflight cannot know that in advance, so a
`cache` run needs its key (and makes its call) too.
"""

from __future__ import annotations

import os
import urllib.error
import urllib.request
from dataclasses import replace

from rich.console import Console

from capbench.core.errors import ConfigError, LLMAuthError, LLMError, LLMRequestRefused
from capbench.llm.base import PROVIDER_KINDS, BackendSpec, CallKey, LLMRequest

_PROBE_TIMEOUT_S = 5.0
# The test call's own limits: it answers in seconds or says why not.
_CALL_TIMEOUT_S = 30.0
_CALL_RETRIES = 2


def preflight(spec: BackendSpec, models: tuple[str, ...], api_base: str | None, *,
              call: bool = False) -> float:
    """Raise `ConfigError` for the first of `models` the run could not reach; with `call`,
    make one 1-token call to each. Returns the USD those calls cost."""
    console = Console(stderr=True, highlight=False)
    if spec.kind not in PROVIDER_KINDS:
        console.print(f"[dim]preflight: no test call (llm.backend {spec.kind} calls no "
                      "provider)[/dim]")
        return 0.0
    for model in models:
        if api_base is None:
            _need_key(model, _missing_keys(spec.kind, model))
        else:
            _probe(model, api_base)
    if not call:
        console.print("[dim]preflight: keys and servers checked; no test call "
                      "(--no-preflight-call)[/dim]")
        return 0.0
    return sum(_test_call(spec, model, api_base, console) for model in models)


def _test_call(spec: BackendSpec, model: str, api_base: str | None, console: Console) -> float:
    """One `max_tokens=1` call to `model`, outside the cassette; its cost in USD."""
    from capbench.llm import build_backend

    backend = build_backend(replace(spec, cassette=None, cassette_mode=None,
                                    max_retries=min(spec.max_retries, _CALL_RETRIES),
                                    timeout_s=min(spec.timeout_s, _CALL_TIMEOUT_S)))
    request = LLMRequest(model=model, messages=[{"role": "user", "content": "Say OK."}],
                         max_tokens=1, api_base=api_base)
    skip = "(--no-preflight-call skips this test)"
    try:
        response = backend.complete(request, CallKey("preflight", 0))
    except LLMAuthError as exc:
        raise ConfigError(f"model {model!r}: the provider rejected the key on a 1-token test "
                          f"call: {exc}; set the right key {skip}") from None
    except LLMRequestRefused as exc:  # it answered, so it is reachable and the key works
        console.print(f"[dim]preflight: {model} answered the test call (refusing its "
                      f"1-token request: {exc})[/dim]")
        return 0.0
    except LLMError as exc:
        raise ConfigError(f"model {model!r}: a 1-token test call failed: {exc}; start or fix "
                          f"the provider, or check llm.api_base {skip}") from None
    console.print(f"[dim]preflight: {model} answered a 1-token test call in "
                  f"{response.latency_s:.1f} s[/dim]")
    return response.cost_usd or 0.0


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

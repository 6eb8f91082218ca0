"""`build_backend` wires a `BackendSpec` to backends; `capbench --help` never imports litellm."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from capbench.core.errors import ConfigError
from capbench.llm import (
    BackendSpec,
    CachingBackend,
    LiteLLMBackend,
    RecordingBackend,
    ReplayBackend,
    build_backend,
)
from capbench.llm.base import CallKey
from capbench.llm.openai_compatible import OpenAICompatibleBackend
from capbench.run.config import LLMConfig
from tests.llm.fakes import EchoBackend, user_request


@pytest.mark.parametrize(("kind", "cls"), [("litellm", LiteLLMBackend),
                                          ("openai", OpenAICompatibleBackend)])
def test_a_provider_spec_builds_a_configured_backend(kind: str, cls: type) -> None:
    spec = BackendSpec(kind=kind, timeout_s=12.0, max_retries=3, max_concurrency=2,
                       prices={"openai/local": (1.0, 2.0)})
    backend = build_backend(spec)
    assert isinstance(backend, cls)
    assert (backend.timeout_s, backend.policy.max_retries, backend.cap.limit) == (12.0, 3, 2)
    assert backend.prices == {"openai/local": (1.0, 2.0)}


@pytest.mark.parametrize(("mode", "wrapper"), [("record", RecordingBackend),
                                               ("cache", CachingBackend)])
def test_cassette_modes_wrap_the_model_backend(tmp_path: Path, mode: str, wrapper: type) -> None:
    spec = BackendSpec(kind="litellm", cassette=tmp_path / "c.jsonl", cassette_mode=mode)
    backend = build_backend(spec)
    assert isinstance(backend, wrapper) and backend.name == "litellm"


def test_replay_spec_builds_a_strict_replay(tmp_path: Path) -> None:
    path = tmp_path / "c.jsonl"
    RecordingBackend(EchoBackend(), path).complete(user_request("hi"), CallKey("ep", 0))
    backend = build_backend(BackendSpec(kind="replay", cassette=path))
    assert isinstance(backend, ReplayBackend)
    assert backend.complete(user_request("hi"), CallKey("ep", 0)).replayed


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (BackendSpec(kind="replay"), "'replay' needs llm.cassette"),
        (BackendSpec(kind="replay", cassette=Path("c.jsonl"), cassette_mode="record"),
         "only reads its cassette"),
        (BackendSpec(kind="litellm", cassette=Path("c.jsonl")), "also set llm.cassette_mode"),
        (BackendSpec(kind="litellm", cassette_mode="cache"), "needs llm.cassette"),
    ],
)
def test_contradictory_specs_are_config_errors(spec: BackendSpec, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        build_backend(spec)
    # The config schema states the same rule in the same words (one rule, one place).
    raw = {"backend": spec.kind, "model": "m", "cassette": spec.cassette,
           "cassette_mode": spec.cassette_mode}
    with pytest.raises(ValueError, match=message):
        LLMConfig.model_validate(raw)


def _in_a_fresh_process(script: str) -> str:
    """What `script` prints in a new interpreter, where no test has imported anything."""
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, check=True).stdout


def test_cli_help_and_backend_building_do_not_import_litellm() -> None:
    script = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from capbench.cli import app\n"
        "from capbench.llm import BackendSpec, build_backend\n"
        "assert CliRunner().invoke(app, ['--help']).exit_code == 0\n"
        "build_backend(BackendSpec(kind='litellm'))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'litellm'))\n"
    )
    assert _in_a_fresh_process(script).strip() == "[]"


def test_an_unknown_kind_names_the_field_and_the_known_kinds() -> None:
    with pytest.raises(ConfigError, match=r"llm\.backend: unknown backend kind 'grpc'; "
                                          r"choose one of litellm, openai, replay, scripted"):
        build_backend(BackendSpec(kind="grpc"))


def test_the_scripted_kind_is_built_in_a_fresh_process_without_registering_it() -> None:
    """No import order matters: `capbench.llm` names where `scripted` lives and imports it
    when the first one is built; nothing had to import `capbench.standin` first."""
    script = (
        "import sys\n"
        "from pathlib import Path\n"
        "from capbench.llm import BackendSpec, build_backend\n"
        "assert 'capbench.standin' not in sys.modules\n"
        "plain = build_backend(BackendSpec(kind='scripted'))\n"
        "wrapped = build_backend(BackendSpec(kind='scripted', cassette=Path('c.jsonl'),\n"
        "                                    cassette_mode='record'))\n"
        "print(type(plain).__name__, type(wrapped).__name__, wrapped.name)\n"
    )
    assert _in_a_fresh_process(script).split() == [
        "ScriptedBackend", "RecordingBackend", "scripted"]


def test_a_registered_kind_is_built_and_replaces_a_declared_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import capbench.llm as llm
    from capbench.standin import ScriptedBackend

    monkeypatch.setattr(llm, "_FACTORIES", {})
    mine = ScriptedBackend(tool_calls=False)
    llm.register_backend("mine", lambda spec: mine)
    llm.register_backend("litellm", lambda spec: mine)
    assert build_backend(BackendSpec(kind="mine")) is mine
    assert build_backend(BackendSpec(kind="litellm")) is mine

"""Test helpers for the runner: configs on disk, the CLI as a user starts it, and a fake
episode runner.

`FakeRunner` runs in real worker processes (it is imported there by name, so it lives in
this module, not in a test file) and misbehaves on request: the episode ids listed in the
`CAPBENCH_FAKE_BEHAVIOUR` environment variable (JSON, inherited by the workers, and not
part of the config so a resumed run sees the same config) hang, run slowly (1 s), crash
their worker, raise, or report the provider variables their worker can see, so timeouts,
deaths and leaks can be provoked on purpose. Every other episode gets a deterministic
outcome from its index.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from capbench.llm.base import LLMBackend
from capbench.llm.secrets import is_provider_variable
from capbench.results.record import EpisodeRecord
from capbench.run.config import RunConfig, parse_config
from capbench.run.episode import EpisodeKey, EpisodeSpec, build_episode_for, record_identity


def base_config(tmp_path: Path, **sections: Any) -> dict[str, Any]:
    """A small oracle config on the fig2 suite, writing into tmp_path/run."""
    raw: dict[str, Any] = {
        "name": "test",
        "strategy": {"name": "oracle"},
        "tasks": {"suite": "fig2", "episodes_per_cell": 1, "seed": 0},
        "execution": {"workers": 2, "episode_time_limit_s": 60, "memory_limit_mb": None},
        "output": {"dir": str(tmp_path / "run")},
    }
    for section, values in sections.items():
        raw[section] = {**raw.get(section, {}), **values} if isinstance(values, dict) else values
    return raw


def write_config(path: Path, raw: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    return path


BEHAVIOUR_VAR = "CAPBENCH_FAKE_BEHAVIOUR"
REPO = Path(__file__).resolve().parents[2]


def user_env(**extra: str) -> dict[str, str]:
    """The environment a user's shell gives capbench: no provider keys, this checkout first."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**env, **extra}


def _default_sigint() -> None:
    """A job started with `&` inherits SIGINT ignored; a terminal's capbench does not."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_capbench(*args: str, cwd: Path = REPO, env: dict[str, str] | None = None
                   ) -> subprocess.Popen[str]:
    """`capbench ARGS` in its own session (so a signal can reach its whole group)."""
    return subprocess.Popen([sys.executable, "-m", "capbench", *args], cwd=cwd,
                            env=env or user_env(), start_new_session=True,
                            preexec_fn=_default_sigint, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def capbench(*args: str, cwd: Path = REPO, env: dict[str, str] | None = None,
             timeout_s: float = 600) -> subprocess.CompletedProcess[str]:
    """Run `capbench ARGS` to its end."""
    process = start_capbench(*args, cwd=cwd, env=env)
    out, err = process.communicate(timeout=timeout_s)
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def resume_hint(text: str) -> list[str]:
    """The `capbench resume ...` command a message names (between backticks), as argv."""
    found = re.findall(r"`(capbench resume [^`]*)`", " ".join(text.split()))
    assert len(found) == 1, f"no single resume command in: {text}"
    return shlex.split(found[0])[1:]  # without the leading "capbench"


def tree_bytes(directory: Path) -> dict[str, tuple[bytes, int]]:
    """Every file below `directory`: its bytes and modification time (ns)."""
    return {str(p.relative_to(directory)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


def fake_config(tmp_path: Path, **execution: Any) -> RunConfig:
    return parse_config(base_config(tmp_path, execution=execution))


def behaviour_env(behaviour: dict[str, str]) -> str:
    """The env var value making `FakeRunner` misbehave: episode id (or "init") -> action."""
    return json.dumps(behaviour)


def fake_outcome(index: int) -> str:
    return "success" if index % 2 == 0 else "failure"


class FakeRunner:
    """Stands in for `EpisodeRunner` inside a worker."""

    def __init__(self, spec: EpisodeSpec, worker: str, backend: LLMBackend | None = None) -> None:
        self._behaviour: dict[str, str] = json.loads(os.environ.get(BEHAVIOUR_VAR, "{}"))
        if self._behaviour.get("init") == "raise":
            raise RuntimeError("fake start-up failure")
        self._spec = spec
        self._worker = worker

    def __call__(self, key: EpisodeKey) -> EpisodeRecord:
        episode = build_episode_for(self._spec, key)
        action = self._behaviour.get(key.id)
        if action == "hang":
            time.sleep(600)
        elif action == "slow":
            time.sleep(1.0)
        elif action == "crash":
            os._exit(3)
        elif action == "raise":
            raise RuntimeError("fake runner bug")
        outcome = fake_outcome(key.index)
        reason = "fake"
        if action == "report_env":  # which provider variables this worker can see
            reason = json.dumps(sorted(n for n in os.environ if is_provider_variable(n)))
        return EpisodeRecord(
            **record_identity(episode, self._spec), outcome=outcome,
            success=outcome == "success", reason=reason, worker=self._worker,
        )


# A program that keeps a code process busy on the CPU for about `BURN_LOOPS` iterations.
BURN_PROGRAM = "total = 0\nfor i in range({loops}):\n    total += i * i\n"
BURN_LOOPS_VAR = "CAPBENCH_FAKE_BURN_LOOPS"


class BurnRunner(FakeRunner):
    """Runs `BURN_PROGRAM` (the loop count from the environment) in the episode's code
    process, so the run's CPU includes a known amount that only a code process spent."""

    def __call__(self, key: EpisodeKey) -> EpisodeRecord:
        from capbench.isolation.code_process import CodeProcess

        code = CodeProcess({}, budget_s=60.0)
        try:
            result = code.run(BURN_PROGRAM.format(loops=int(os.environ[BURN_LOOPS_VAR])),
                              names=())
        finally:
            code.close()
        record = super().__call__(key)
        return record.model_copy(update={"reason": result.status})


ZYGOTE_SLEEP_S = 0.5  # long enough that both workers of a run take episodes


def parent_of(pid: int) -> int:
    """The parent pid of process `pid` (Linux /proc)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


class ZygoteRunner(FakeRunner):
    """Runs a line in the episode's code process and reports, as the record's reason
    (JSON), the zygote it came from, that zygote's parent and this worker's pid. The
    behaviour `kill_zygote` then kills that zygote, as an OOM kill would."""

    def __call__(self, key: EpisodeKey) -> EpisodeRecord:
        from capbench.isolation.code_process import CodeProcess

        code = CodeProcess({}, budget_s=10.0)
        try:
            result = code.run("x = 6 * 7", names=(), returns=["x"])
            zygote = parent_of(code.pid)
            seen = {"x": result.values.get("x"), "zygote": zygote,
                    "zygote_parent": parent_of(zygote), "worker": os.getpid()}
        finally:
            code.close()
        if self._behaviour.get(key.id) == "kill_zygote":
            os.kill(zygote, signal.SIGKILL)
        time.sleep(ZYGOTE_SLEEP_S)
        record = super().__call__(key)
        return record.model_copy(update={"reason": json.dumps(seen)})

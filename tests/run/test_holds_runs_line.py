"""`try` and `chat` hold the line `capbench run` holds: the same preflight (no key, exit 2,
naming the variable, nothing written) and exit 3 when an instruction ended in llm_error,
with no pictures of a scene nobody touched."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pexpect
import pytest

from capbench.report import load_run
from tests.llm.fakes import Reply, error_body, fake_openai
from tests.run.sessions import REPO, cli_env

REFUSED = Reply(status=401, body=error_body("Incorrect API key provided", "authentication_error"))


def capbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "capbench", *args], cwd=REPO, env=cli_env(),
                          capture_output=True, text=True, timeout=300)


def test_try_without_a_key_stops_before_anything_runs(tmp_path: Path) -> None:
    done = capbench("try", "stack the blocks", "--model", "openai/gpt-4o", "--output",
                    str(tmp_path / "run"))
    assert done.returncode == 2, done.stdout + done.stderr
    assert "OPENAI_API_KEY" in done.stderr and "export OPENAI_API_KEY=" in done.stderr
    assert not (tmp_path / "run").exists()


def test_chat_without_a_key_stops_before_the_prompt(tmp_path: Path) -> None:
    child = pexpect.spawn(sys.executable, ["-m", "capbench", "chat", "--model", "openai/gpt-4o",
                                           "--output", str(tmp_path / "run")], cwd=REPO,
                          env=cli_env(), encoding="utf-8", timeout=120, dimensions=(50, 200))
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2 and "OPENAI_API_KEY" in child.before
    assert "chat>" not in child.before and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_try_exits_3_when_the_model_refuses_every_call(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with fake_openai(lambda _: REFUSED) as server:
        done = capbench("try", "put the red block on the blue block", "--model",
                        "openai/fake-model", "--api-base", server.api_base, "--seed", "1",
                        "--output", str(out))
    assert done.returncode == 3, done.stdout + done.stderr
    [record] = load_run(out).records
    assert record.outcome == "llm_error"
    assert "no pictures" in done.stdout and not list(out.glob("try*"))
    assert "ended in llm_error" in done.stderr


@pytest.mark.slow
def test_chat_exits_3_after_a_session_with_an_llm_error(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with fake_openai(lambda _: REFUSED) as server:
        child = pexpect.spawn(sys.executable, [
            "-m", "capbench", "chat", "--model", "openai/fake-model", "--api-base",
            server.api_base, "--seed", "1", "--output", str(out)], cwd=REPO, env=cli_env(),
            encoding="utf-8", timeout=180, dimensions=(50, 200))
        child.expect_exact("chat> ")
        child.sendline("put the red block on the blue block")
        child.expect_exact("chat> ")
        assert "llm_error" in child.before
        child.sendline(":quit")
        child.expect(pexpect.EOF)
        child.close()
    assert child.exitstatus == 3, child.before
    assert [r.outcome for r in load_run(out).records] == ["llm_error"]

"""The built wheel runs on its own: from a fresh venv, outside the repository.

The wheel is built from this checkout and installed with `--no-deps` into a venv that
sees the dependencies of the interpreter running the tests, so nothing is downloaded.
`--system-site-packages` would not do: a venv made from inside a venv sees the base
Python's packages, not the outer venv's, so the new venv is pointed at the running
interpreter's own site directories instead (`_see_these_packages`). Every command runs
with the repository off the path and a temporary folder as the working directory, and
the test first checks that the venv imports the wheel's capbench, not the checkout's.
Then: `capbench init`, the offline demo, and a `cot` run over litellm and HTTP against a
local fake provider, which needs the packaged prompts.
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

from tests.llm.fakes import answer_as_scripted_model, fake_openai

REPO = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(root / "dist"), str(REPO)],
                   check=True, capture_output=True, timeout=600)
    (wheel,) = (root / "dist").glob("capbench-*.whl")
    subprocess.run([sys.executable, "-m", "venv", str(root / "venv")], check=True, timeout=300)
    python = root / "venv" / "bin" / "python"
    _see_these_packages(python)
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--ignore-installed", str(wheel)], check=True, capture_output=True,
                   timeout=600)
    return root / "venv"


def _see_these_packages(python: Path) -> None:
    """Make `python`'s venv see, after its own site-packages, every site directory the
    interpreter running the tests sees (a venv's, its base's if it inherits them, the
    user's), with their `.pth` files processed as `site` does."""
    dirs = [*site.getsitepackages(), *([site.getusersitepackages()] if site.ENABLE_USER_SITE
                                       else [])]
    probe = "import sysconfig; print(sysconfig.get_path('purelib'))"
    own = subprocess.run([str(python), "-c", probe], check=True, capture_output=True,
                         text=True).stdout.strip()
    lines = [f"import site; site.addsitedir({d!r})" for d in dirs if Path(d).is_dir()]
    (Path(own) / "zz_outer_site.pth").write_text("\n".join(lines) + "\n")


def _env() -> dict[str, str]:
    """No repository on the path, no API keys."""
    return {k: v for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "VIRTUAL_ENV") and not k.endswith("_API_KEY")}


def capbench(venv: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(venv / "bin" / "capbench"), *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=600)


def test_the_venv_imports_the_wheels_capbench(venv: Path, tmp_path: Path) -> None:
    probe = ("import json, capbench, capbench.core.data as d; "
             "print(json.dumps([capbench.__file__, str(d.data_dir('prompts'))]))")
    shown = subprocess.run([str(venv / "bin" / "python"), "-c", probe], cwd=tmp_path,
                           env=_env(), capture_output=True, text=True, check=True)
    module, prompts = (Path(p) for p in json.loads(shown.stdout))
    assert module.is_relative_to(venv), module
    assert prompts.is_relative_to(venv) and (prompts / "cot" / "system.txt").is_file()
    assert not module.is_relative_to(REPO)


def test_init_then_the_demo_from_outside_the_repository(venv: Path, tmp_path: Path) -> None:
    made = capbench(venv, tmp_path, "init", "starter")
    assert made.returncode == 0, made.stderr
    ran = capbench(venv, tmp_path, "run", "starter/demo.yaml", "-n", "3", "--no-progress")
    assert ran.returncode == 0, ran.stderr + ran.stdout
    # Each run of a config gets a fresh results/<name>/<time> directory.
    (run_dir,) = (tmp_path / "results" / "demo").iterdir()
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["outcome"] for line in lines] == ["success"] * 3
    report = capbench(venv, tmp_path, "report", "results/demo", "--format", "json")
    assert report.returncode == 0, report.stderr
    assert json.loads(report.stdout)["runs"][0]["overall"]["successes"] == 3
    # The demo's episodes are in the wheel's shipped floors: none is computed.
    assert json.loads(report.stdout)["runs"][0]["overall"]["floor"]["pairs"] == 3
    assert "computing" not in report.stderr


def test_a_cot_config_against_a_local_provider(venv: Path, tmp_path: Path) -> None:
    assert capbench(venv, tmp_path, "init", ".").returncode == 0
    with fake_openai(answer_as_scripted_model) as server:
        ran = capbench(venv, tmp_path, "run", "local_server.yaml", "-n", "2", "--no-progress",
                       "--set", f"llm.api_base={server.api_base}", "-o", "out")
        # The first request is the run's 1-token preflight call, then the episodes'.
        preflight, *served = server.received
    assert ran.returncode == 0, ran.stderr + ran.stdout
    assert preflight.body.get("max_tokens") == 1
    records = [json.loads(line) for line in (tmp_path / "out" / "episodes.jsonl").open()]
    assert [r["outcome"] for r in records] == ["success"] * 2, [r["reason"] for r in records]
    assert {r["strategy"] for r in records} == {"cot"}
    assert len(served) == sum(r["usage"]["calls"] for r in records) == 2
    system = served[0].body["messages"][0]["content"]
    assert system.startswith("Role: cot/")  # the packaged prompt reached the provider

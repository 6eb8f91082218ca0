"""The example strategy package (examples/capbench-example-strategy/), installed as a
researcher would install their own, runs through `capbench run` and `capbench report`,
found by its entry point and by `module:Class`, offline through the scripted stand-in.

It is installed into a folder of its own (`pip install --target`), reached through
PYTHONPATH in the child processes only: this environment never sees it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from capbench.policy.registry import ENTRY_POINT_GROUP

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "capbench-example-strategy"
LABEL = "(api_doc, persona 'a terse robot programmer') · scripted"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example installed into a fresh folder (built from a copy: the repo stays clean)."""
    root = tmp_path_factory.mktemp("example")
    source = root / "src"
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info",
                                                                   "__pycache__"))
    target = root / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target), str(source)],
                   check=True, capture_output=True, text=True, timeout=600)
    return target


def capbench(args: list[str], site: Path | None, cwd: Path) -> subprocess.CompletedProcess[str]:
    paths = [str(REPO), *([str(site)] if site is not None else [])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths), "NO_COLOR": "1",
           "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "capbench", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["one_shot", "capbench_example_strategy:OneShot"])
def test_the_example_runs_and_reports_by_entry_point_and_by_module_and_class(
        site: Path, tmp_path: Path, name: str) -> None:
    out = tmp_path / "run"
    done = capbench(["run", str(EXAMPLE / "one_shot.yaml"), "--set", f"strategy.name={name}",
                     "--set", f"output.dir={out}", "--set", "tasks.episodes_per_cell=1"],
                    site, tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 6 and {r["outcome"] for r in records} == {"success"}
    assert {r["strategy"] for r in records} == {name}
    for record in records:  # asked once, with the example's own prompt
        calls = [e for e in record["trace"] if e["kind"] == "llm_call"]
        assert len(calls) == 1 and calls[0]["name"] == "ask"
        system = calls[0]["detail"]["messages"][0]["content"]
        assert system.startswith("Role: one_shot/ask\nYou are a terse robot programmer.")
    report = capbench(["report", str(out)], site, tmp_path)
    assert report.returncode == 0, report.stdout + report.stderr
    assert f"{name} {LABEL}" in report.stdout
    assert "6/6" in report.stdout


@pytest.mark.slow
def test_without_the_package_on_the_path_its_name_is_a_config_error(
        site: Path, tmp_path: Path) -> None:
    assert "one_shot" not in {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    for name, needle in [("one_shot", "unknown strategy 'one_shot'"),
                         ("capbench_example_strategy:OneShot", "does not import")]:
        done = capbench(["validate", str(EXAMPLE / "one_shot.yaml"),
                         "--set", f"strategy.name={name}"], None, tmp_path)
        assert done.returncode == 2, done.stdout + done.stderr
        assert "strategy.name" in done.stdout + done.stderr
        assert needle in done.stdout + done.stderr
    listed = capbench(["validate", str(EXAMPLE / "one_shot.yaml"),
                       "--set", "strategy.name=one_shoot"], site, tmp_path)
    assert listed.returncode == 2 and "installed plug-ins: one_shot" in listed.stdout + \
        listed.stderr

"""The report reads what a run settled and never needs the policy or run layers: it renders
in a process where importing `capbench.policy` or `capbench.run` fails."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.report.synth import FIG2_CELLS, make_record, write_run

REPO = Path(__file__).resolve().parents[2]

# A meta-path hook that makes the forbidden packages unimportable, then the command.
FORBID = """
import sys
class Forbid:
    def find_spec(self, name, path=None, target=None):
        if any(name == p or name.startswith(p + ".") for p in ("capbench.policy", "capbench.run")):
            raise ImportError(f"{name} is forbidden here")
        return None
sys.meta_path.insert(0, Forbid())
"""
REPORT = FORBID + """
sys.argv = ["capbench", *sys.argv[1:]]
import runpy
runpy.run_module("capbench", run_name="__main__")
"""


def _forbidden(program: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", program, *args], cwd=REPO, text=True,
                          capture_output=True, timeout=300,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "COLUMNS": "200"})


def _run_dir(tmp_path: Path) -> Path:
    records = [make_record(split, template, i, "success" if i % 2 else "failure",
                           strategy="cap", model="m")
               for split, template in FIG2_CELLS[:2] for i in range(3)]
    return write_run(tmp_path / "cap", records, name="cap", strategy="cap", model="m",
                     strategy_options={"fewshot": "turns"})


def test_the_hook_makes_policy_unimportable() -> None:
    """The check could fail: in that process, the import the report used to make fails."""
    found = _forbidden(FORBID + "import capbench.policy.registry")
    assert found.returncode == 1 and "capbench.policy is forbidden here" in found.stderr
    found = _forbidden(FORBID + "import capbench.run.config")
    assert found.returncode == 1 and "forbidden here" in found.stderr


def test_the_report_renders_the_settled_label_without_policy(tmp_path: Path) -> None:
    run = _run_dir(tmp_path)
    shown = _forbidden(REPORT, "report", str(run), "--no-floor", "--format", "json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["runs"][0]["label"] == "cap (no api_doc, fewshot turns) · m"
    for form in ("table", "markdown", "csv"):
        shown = _forbidden(REPORT, "report", str(run), "--no-floor", "--format", form)
        assert shown.returncode == 0, shown.stderr
        assert "cap (no api_doc, fewshot turns) · m" in shown.stdout


def test_an_old_manifest_renders_without_policy_from_what_it_holds(tmp_path: Path) -> None:
    """A manifest written before runs were settled has no label: the report shows the
    strategy and the model its config names."""
    run = _run_dir(tmp_path)
    manifest = json.loads((run / "manifest.json").read_text())
    del manifest["run"]
    (run / "manifest.json").write_text(json.dumps(manifest))
    shown = _forbidden(REPORT, "report", str(run), "--no-floor", "--format", "json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["runs"][0]["label"] == "cap · m"

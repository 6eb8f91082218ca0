"""What CI runs is what the README says, and the install is pinned and safe."""

from __future__ import annotations

import re
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

REPO = Path(__file__).resolve().parents[1]
COMPROMISED_LITELLM = ("1.82.7", "1.82.8")


def _project() -> dict:  # type: ignore[type-arg]
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


def _pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not name==version"
            pins[canonicalize_name(name)] = version.strip()
    return pins


def test_the_readmes_test_command_is_what_ci_runs() -> None:
    readme = (REPO / "README.md").read_text()
    block = re.search(r"## Tests\n\n```bash\n(.+?)\n```", readme, re.DOTALL)
    assert block is not None
    install, test = (part.strip() for part in block.group(1).split("&&"))
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    assert f"python -m {install}" in ci
    assert ci[-1] == test == "python -m pytest"
    assert "-c constraints.txt" in install


def test_ci_runs_the_test_command_inside_a_fresh_venv() -> None:
    """The README's command is run where a user runs it: in a venv made for the run, not
    the machine's own Python (where tests/test_wheel.py once passed and a venv failed)."""
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    made = ci.index('python -m venv "$VENV"')
    entered = ci.index('source "$VENV/bin/activate"')
    assert any(line.startswith('VENV="$(mktemp -d)') for line in ci[:made]), "a new folder"
    later = [i for i, line in enumerate(ci) if line.startswith("python -m ")
             and i != made]
    assert later and made < entered < min(later), "install, ruff and pytest run in the venv"


def test_every_dependency_is_pinned_in_the_constraints() -> None:
    pins = _pins()
    project = _project()
    wanted = project["dependencies"] + [r for extra in ("test", "ray")
                                        for r in project["optional-dependencies"][extra]]
    for line in wanted:
        req = Requirement(line)
        name = canonicalize_name(req.name)
        assert name in pins, f"{name} is not in constraints.txt (python .ci/lock.py)"
        assert req.specifier.contains(pins[name], prereleases=True), (name, pins[name])


def test_litellms_compromised_releases_are_excluded() -> None:
    (litellm,) = [Requirement(r) for r in _project()["dependencies"]
                  if Requirement(r).name == "litellm"]
    for bad in COMPROMISED_LITELLM:
        assert not litellm.specifier.contains(bad), f"litellm {bad} is allowed"
    assert litellm.specifier.contains("1.82.6") and litellm.specifier.contains("1.82.9")
    assert _pins()["litellm"] not in COMPROMISED_LITELLM
    assert Version(_pins()["litellm"]) >= Version("1.40")

"""Write constraints.txt: the exact versions of capbench's dependencies in this environment.

Walks the requirements of capbench[test,ray], as pyproject.toml states them, through the
installed distributions (markers evaluated here), so only what capbench pulls in is
pinned, not whatever else the environment holds. Run it in an environment where `.ci/run` passed:

    python .ci/lock.py > constraints.txt
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

EXTRAS = ("test", "ray")
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def root_requirements() -> list[Requirement]:
    project = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))["project"]
    lines = list(project["dependencies"])
    for extra in EXTRAS:
        lines += project["optional-dependencies"][extra]
    return [Requirement(line) for line in lines]


def closure() -> dict[str, str]:
    pinned: dict[str, str] = {}
    todo = [(canonicalize_name(r.name), frozenset(r.extras)) for r in root_requirements()
            if r.marker is None or r.marker.evaluate()]
    seen: set[tuple[str, frozenset[str]]] = set()
    while todo:
        name, extras = todo.pop()
        if (name, extras) in seen:
            continue
        seen.add((name, extras))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # not installed here (a marker for another platform)
        pinned[canonicalize_name(dist.metadata["Name"])] = dist.version
        for line in dist.requires or []:
            req = Requirement(line)
            environments = [{"extra": e} for e in extras] or [{"extra": ""}]
            if req.marker is None or any(req.marker.evaluate(env) for env in environments):
                todo.append((canonicalize_name(req.name), frozenset(req.extras)))
    return pinned


def main() -> None:
    print("# Exact versions of capbench[test,ray]'s dependencies, from an environment where")
    print(f"# .ci/run passed (CPython {platform.python_version()}, {sys.platform}). Regenerate")
    print("# with: python .ci/lock.py > constraints.txt")
    print("# Install with: pip install -c constraints.txt -e '.[test,ray]'")
    for name, version in sorted(closure().items()):
        print(f"{name}=={version}")


if __name__ == "__main__":
    main()

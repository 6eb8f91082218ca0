"""Where a run came from: package versions and the capbench checkout's git commit.

Read from package metadata and git, never by importing the packages: importing litellm
in the runner for its version would cost seconds.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path


def versions(packages: list[str]) -> dict[str, str | None]:
    """Python's version and each package's (None when it is not installed)."""
    found: dict[str, str | None] = {"python": platform.python_version()}
    for name in packages:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def git_state() -> tuple[str | None, bool | None]:
    """The commit of the capbench checkout (and whether it has local changes), if it is one."""
    where = str(Path(__file__).resolve().parent)
    try:
        commit = subprocess.run(["git", "-C", where, "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", where, "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit, bool(status.strip())

"""How capbench starts another Python of its own: a worker, a zygote, a helper server.

`python -m capbench.x` puts the current directory first on `sys.path`, ahead of
`PYTHONPATH` and site-packages, so a run started from a folder that holds another
`capbench/` would run that one in its workers. `module_command` starts the module with
`-c` and a first path entry that is the folder holding the capbench this process
imported; the current directory is not on the new process's path, and `PYTHONPATH` keeps
working after that entry (editable checkouts, tests).
"""

from __future__ import annotations

import sys
from pathlib import Path

# The folder that holds the imported `capbench` package (a checkout or site-packages).
CAPBENCH_ROOT = str(Path(__file__).resolve().parents[1])

_BOOTSTRAP = ("import runpy, sys; sys.path[0] = {root!r}; "
              "runpy.run_module({module!r}, run_name='__main__', alter_sys=True)")


def module_command(module: str, *args: str) -> list[str]:
    """The argv that runs `module` as `__main__` (like `python -m`) with `args`, with this
    process's capbench first on the path and the current directory not on it."""
    return [sys.executable, "-c", _BOOTSTRAP.format(root=CAPBENCH_ROOT, module=module), *args]

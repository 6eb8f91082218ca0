"""How capbench starts another Python of its own: a worker, a zygote, a helper server.

`python -m capbench.x` puts the current directory first on `sys.path`, ahead of
`PYTHONPATH` and site-packages, so a run started from a folder that holds another
`capbench/` would run that one in its workers. `module_command` starts the module with
`-c` and this process's own `sys.path` (absolute), with the folder holding the capbench
this process imported first; the current directory is not on the new process's path, and
what `PYTHONPATH` added here is there too (editable checkouts, tests). It starts with `-S`
(no `site`): the path is given whole, so the `.pth` files need not run again; that saves
about 90 ms of CPU per process (measured: `python -c pass` against `python -S -c pass`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# The folder that holds the imported `capbench` package (a checkout or site-packages).
CAPBENCH_ROOT = str(Path(__file__).resolve().parents[2])

_BOOTSTRAP = ("import runpy, sys; sys.path[:] = {path!r}; "
              "runpy.run_module({module!r}, run_name='__main__', alter_sys=True)")


def child_path() -> list[str]:
    """The `sys.path` of a Python capbench starts: this process's, absolute (a relative
    entry would mean the child's current directory), this capbench's folder first."""
    entries = [os.path.abspath(p) if p else os.getcwd() for p in sys.path]
    return [CAPBENCH_ROOT, *dict.fromkeys(p for p in entries if p != CAPBENCH_ROOT)]


def module_command(module: str, *args: str) -> list[str]:
    """The argv that runs `module` as `__main__` (like `python -m`) with `args`, on
    `child_path()`: this capbench first, the current directory not on it."""
    bootstrap = _BOOTSTRAP.format(path=child_path(), module=module)
    return [sys.executable, "-S", "-c", bootstrap, *args]

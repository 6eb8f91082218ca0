"""The `capbench` command: the root app, which gathers every module in `capbench.commands`.

This is the one place a `CapbenchError` becomes a message and an exit code: commands
raise, the root group catches, prints one line through rich (no traceback) and exits
with the error's `exit_code`.

`main` is the command as the console script and `python -m capbench` start it: the app,
plus what only a whole process may do. A `capbench run` starts its first worker before
the command line is even parsed (typer's parse costs about 0.1 s of CPU); numpy in this
process gets one BLAS thread; and once the command has returned, the process runs its
exit handlers and ends without tearing the interpreter down (about 70 ms of CPU after a
run: freeing every module and object), unless a non-daemon thread still runs. Every file
capbench writes is closed (or written unbuffered) by then. docs/scale.md, "Start-up".
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from typing import Any

import typer
from typer.core import TyperGroup

from capbench.commands import command_apps, print_error
from capbench.commands.run import workers_ahead
from capbench.core.errors import CapbenchError


class _CapbenchGroup(TyperGroup):
    """The root command; every subcommand runs inside its `invoke`."""

    def invoke(self, ctx: typer.Context) -> Any:
        try:
            return super().invoke(ctx)
        except CapbenchError as exc:
            print_error(exc)
            raise typer.Exit(exc.exit_code) from None


app = typer.Typer(
    name="capbench",
    cls=_CapbenchGroup,
    help="Benchmark LLM-written robot code policies on a simulated UR5e tabletop.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)

for _commands in command_apps():
    app.add_typer(_commands)


# numpy's OpenBLAS starts a thread per core at import, and they spin: 50 ms of CPU for
# nothing in a process that multiplies no big matrix (measured with `perf stat` on
# `python -c "import numpy"`: 110 against 60 ms). A user's own setting wins.
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def main() -> None:
    """`capbench`: the app, a run's first worker started ahead, and a quick exit."""
    for name, value in _ONE_THREAD.items():
        os.environ.setdefault(name, value)
    try:
        with workers_ahead(sys.argv[1:]):
            app(prog_name="capbench")
    except SystemExit as exc:
        code = exc.code
        if not (code is None or isinstance(code, int)) or _threads_running():
            raise
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code or 0)


def _threads_running() -> bool:
    """Whether a thread the interpreter would wait for at exit is alive."""
    return any(t.is_alive() and not t.daemon for t in threading.enumerate()
               if t is not threading.main_thread())

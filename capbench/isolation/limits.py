"""Limits inside one process: a friendly in-process time limit and a worker memory cap.

`TimeLimit` interrupts pure-Python code in the calling process (the in-process sandbox
uses it). It cannot stop one long C call (`sum(range(10**12))`, a huge numpy op): signals
are only handled between bytecodes. Model code therefore runs in a code process that the
worker kills at the episode's budget (`capbench.isolation.code_process`); a worker itself
runs under `apply_worker_limits` (an address-space cap, so a bug cannot swap the machine).
"""

from __future__ import annotations

import resource
import signal
import sys
import threading
import time
from dataclasses import dataclass
from types import FrameType
from typing import Any

from capbench.core.errors import ConfigError

# A worker with numpy, pybullet (a scene stepped and rendered) and litellm imported maps
# about 0.5 GiB of address space (docs/sandbox.md has the measurement); 2 GiB leaves room
# for images and GIF frames while a memory bomb still fails fast.
DEFAULT_WORKER_MEMORY_BYTES = 2 * 1024**3
# After the limit, the timer fires again this often until the code has unwound, so a
# `finally` block or a swallowed timeout cannot keep running.
REFIRE_INTERVAL_S = 0.05
# Off the main thread the limit is checked every this many traced opcodes.
TRACE_CHECK_EVERY = 1000


class TimeLimitExceeded(BaseException):
    """Raised inside limited code when its time is up.

    A BaseException so that `except Exception` in the code (or in the API it calls)
    does not swallow it.
    """


class TimeLimit:
    """An in-process time limit on code compiled under `filename`, plus a Ctrl-C watch.

    On the main thread: SIGALRM via `setitimer`, re-fired every `REFIRE_INTERVAL_S` after
    expiry. Elsewhere signals cannot be used, so a `sys.settrace` opcode budget checks the
    clock; CPython drops a trace function that raises, so that fallback fires only once.
    While running it also marks a real SIGINT (`user_interrupted`), so the caller can tell
    a user's Ctrl-C from a KeyboardInterrupt raised by the code and re-raise only the first.
    SIGINT set to be ignored (as in pool workers) stays ignored.
    """

    def __init__(self, seconds: float | None, filename: str) -> None:
        self.seconds = seconds
        self.filename = filename
        self.expired = False
        self.user_interrupted = False
        self._armed = False
        self._deadline = 0.0
        self._ticks = 0
        self._main = threading.current_thread() is threading.main_thread()
        self._old_alarm: Any = None
        self._old_sigint: Any = None
        self._old_trace: Any = None
        self._installed: set[str] = set()

    def start(self) -> None:
        if self._main and signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, None):
            self._old_sigint = signal.signal(signal.SIGINT, self._on_sigint)
            self._installed.add("sigint")
        if self.seconds is None:
            return
        self._deadline = time.monotonic() + self.seconds
        self._armed = True
        if self._main:
            self._old_alarm = signal.signal(signal.SIGALRM, self._on_alarm)
            self._installed.add("alarm")
            signal.setitimer(signal.ITIMER_REAL, self.seconds, REFIRE_INTERVAL_S)
        else:
            self._old_trace = sys.gettrace()
            self._installed.add("trace")
            sys.settrace(self._trace_call)

    def stop(self) -> None:
        """Disarm and restore the previous handlers; safe to call more than once."""
        self._armed = False  # first, so that a timer already in flight does nothing
        if "alarm" in self._installed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, _restorable(self._old_alarm))
        if "trace" in self._installed:
            sys.settrace(self._old_trace)
        if "sigint" in self._installed:
            signal.signal(signal.SIGINT, _restorable(self._old_sigint))
        self._installed.clear()

    def _expire(self) -> None:
        if self._armed:
            self.expired = True
            raise TimeLimitExceeded(f"time limit of {self.seconds:g} s exceeded")

    def _on_alarm(self, signum: int, frame: FrameType | None) -> None:
        self._expire()

    def _trace_call(self, frame: FrameType, event: str, arg: object) -> Any:
        if frame.f_code.co_filename != self.filename:
            return None
        frame.f_trace_opcodes = True  # a one-line `while True: pass` has no line events
        return self._trace_step

    def _trace_step(self, frame: FrameType, event: str, arg: object) -> Any:
        self._ticks += 1
        if self._ticks % TRACE_CHECK_EVERY == 0 and time.monotonic() > self._deadline:
            self._expire()
        return self._trace_step

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        self.user_interrupted = True
        if callable(self._old_sigint):
            self._old_sigint(signum, frame)  # default_int_handler raises KeyboardInterrupt
        else:
            raise KeyboardInterrupt


def _restorable(handler: Any) -> Any:
    """`signal.getsignal` gives None for handlers not set from Python; restore the default."""
    return signal.SIG_DFL if handler is None else handler


@dataclass(frozen=True)
class MemoryUsage:
    """This process's memory, from /proc/self/status (Linux)."""

    rss_bytes: int
    address_space_bytes: int
    peak_address_space_bytes: int


def memory_usage() -> MemoryUsage:
    fields: dict[str, int] = {}
    with open("/proc/self/status") as status:
        for line in status:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmSize", "VmPeak"):
                fields[key] = int(value.split()[0]) * 1024
    return MemoryUsage(fields["VmRSS"], fields["VmSize"], fields["VmPeak"])


def apply_worker_limits(memory_bytes: int | None) -> None:
    """Cap this process's address space (RLIMIT_AS) at `memory_bytes`; None leaves it alone.

    RLIMIT_AS rather than RSS because Linux enforces no RSS limit: with the cap, an
    allocation past it fails at once and surfaces as MemoryError in the code, instead of
    the kernel's OOM killer picking a process. Only the soft limit is lowered, so a
    later call can raise it again. numpy (OpenBLAS maps ~40 MiB per thread, one thread
    per core unless OPENBLAS_NUM_THREADS is set) and pybullet need headroom: a cap below
    what the process already maps is refused with a ConfigError.
    """
    if memory_bytes is None:
        return
    current = memory_usage().address_space_bytes
    if memory_bytes <= current:
        raise ConfigError(
            f"memory limit of {memory_bytes / 2**30:.2f} GiB is below the "
            f"{current / 2**30:.2f} GiB this worker already maps; raise the limit, or set "
            "OPENBLAS_NUM_THREADS=1 before numpy is imported (OpenBLAS maps memory per core)"
        )
    _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY and memory_bytes > hard:
        raise ConfigError(f"memory limit of {memory_bytes} bytes is above the hard limit {hard}")
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, hard))

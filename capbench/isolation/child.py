"""The code process's side: run model code, reach everything else by message.

A `Runtime` lives in a code process forked from the zygote. It holds the episode's
namespaces and the functions model code exported (fgen's), and stubs for the robot API
and the nested LMPs: calling a stub sends `call` to the worker and waits, and while it
waits the worker may send a nested `exec` (CaP's parse_obj_name writes and runs code),
which runs on the same stack. The friendly time limit (SIGALRM, re-fired every 50 ms)
runs only while model code runs, with the budget the worker sent; the worker enforces
the same budget from outside by killing this process.
"""

from __future__ import annotations

import builtins
import os
import signal
import socket
from collections.abc import Callable
from types import FrameType
from typing import Any

import numpy

from capbench.core import errors
from capbench.isolation import check, wire
from capbench.isolation.limits import REFIRE_INTERVAL_S, TimeLimitExceeded

# Exceptions the worker's answer may name; any other becomes a RuntimeError.
_RAISABLE: dict[str, type[BaseException]] = {cls.__name__: cls for cls in (
    errors.UnknownObjectError, errors.WorkspaceError, errors.ActionBudgetError,
    ValueError, TypeError, KeyError, IndexError, ZeroDivisionError, ArithmeticError,
    AttributeError, NameError, RuntimeError, NotImplementedError, OverflowError,
)}


# Run once in the zygote, so that numpy's lazily imported helpers are loaded before any
# code process loses the right to open files.
WARM_UP = """
a = np.array([[3.0, 1.0], [1.0, 2.0]])
b = np.linspace(0, 1, 5)
x = [a.mean(), a.std(), a.var(), a.sum(axis=0), a.max(), a.min(), a.argmax(), np.median(b),
     np.percentile(b, 50), np.round(b, 2), np.sort(b), np.unique(b), np.isclose(b, b).all(),
     np.linalg.norm(a), np.linalg.inv(a), np.linalg.det(a), np.linalg.eig(a), np.linalg.svd(a),
     np.linalg.solve(a, b[:2]), np.linalg.lstsq(a, b[:2], rcond=None), np.polyfit(b, b, 1),
     np.histogram(b), np.cross([1, 0, 0], [0, 1, 0]), np.einsum("ij->j", a), np.clip(b, 0, 1),
     np.interp(0.5, b, b), np.cumsum(b), np.diff(b), np.arctan2(1.0, 1.0), np.cov(a),
     np.corrcoef(a), np.meshgrid(b, b), np.argsort(b), np.stack([b, b]), np.where(b > 0.5),
     np.float64(1.5), np.int64(2), a.astype(int), a.tolist(), a.T @ a, np.nanmean(b),
     np.average(b, weights=b + 1), np.quantile(b, 0.5), np.gradient(b), np.convolve(b, b)]
text = [repr(v) for v in x] + [str(v) for v in x] + [f"{1.5:.2f}", "{:.3f}".format(2.0)]
print(a, b, np.float64(1.0), np.int64(3), [np.float64(2.0)])
"""


class LMPFailure(Exception):
    """Raised into model code when a nested LMP or fgen step failed (the worker says why)."""


class Runtime:
    """One episode's code state in the code process, and its message loop."""

    def __init__(self, sock: socket.socket, *, checks: bool) -> None:
        self.sock = sock
        self.checks = checks
        self.library: dict[str, Any] = {}
        self.namespaces: dict[str, dict[str, Any]] = {}
        self._armed = False
        signal.signal(signal.SIGALRM, self._on_alarm)

    def serve(self) -> None:
        """Answer `exec` messages until the worker closes the channel."""
        try:
            while True:
                message = self._wait()
                if message.get("op") != "exec":
                    return
                wire.send(self.sock, self._exec(message))
        except TimeLimitExceeded:
            self._disarm()
            wire.send(self.sock, {"op": "timeout"})
        except (wire.ChannelClosed, wire.WireError):
            pass

    def _exec(self, message: dict[str, Any]) -> dict[str, Any]:
        namespace = self.namespaces.setdefault(str(message.get("ns", "")), {})
        for name in message.get("names", []):
            namespace[str(name)] = self._stub(str(name))
        namespace.update(self.library)
        namespace.update(wire.decode(message.get("vars", {"$d": []})))
        namespace["np"] = numpy
        code = str(message.get("code", ""))
        result = check.execute(code, namespace) if self.checks else bare_execute(code, namespace)
        reply: dict[str, Any] = {"op": "done", "status": result.status, "error": result.error,
                                 "output": result.output, "values": {"$d": []}}
        if result.status != "completed":
            return reply
        missing = [n for n in message.get("export", []) if not callable(namespace.get(n))]
        if missing:
            reply.update(status="code_error", error=f"the code does not define {missing[0]}()")
            return reply
        for name in message.get("export", []):
            self.library[name] = namespace[name]
        try:
            values = {n: namespace[n] for n in message.get("returns", []) if n in namespace}
            reply["values"] = wire.encode(values)
        except wire.WireError as exc:
            reply.update(status="code_error", error=f"the code's result is not plain data: {exc}")
        return reply

    def _stub(self, name: str) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            return self.call(name, args, kwargs)

        call.__name__ = call.__qualname__ = name
        return call

    def call(self, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        """Ask the worker to run `name(*args, **kwargs)`; run nested code while waiting."""
        try:
            request = {"op": "call", "fn": name, "args": wire.encode(list(args)),
                       "kwargs": wire.encode(kwargs)}
        except wire.WireError as exc:
            raise TypeError(f"{name}: arguments must be plain data ({exc})") from None
        self._disarm()
        wire.send(self.sock, request)
        while True:
            message = self._wait()
            op = message.get("op")
            if op == "exec":
                wire.send(self.sock, self._exec(message))
                self._disarm()
                continue
            if op == "return":
                return wire.decode(message.get("value"))
            cls = _RAISABLE.get(str(message.get("type")), RuntimeError)
            if message.get("type") == "LMPFailure":
                cls = LMPFailure
            raise cls(str(message.get("message", "")))

    def _wait(self) -> dict[str, Any]:
        """The worker's next message; the friendly timer runs again if it resumes code."""
        self._disarm()
        message = wire.receive(self.sock)
        budget = message.get("budget_s")
        if isinstance(budget, (int, float)) and message.get("op") in ("exec", "return", "raise"):
            self._arm(float(budget))
        return message

    def _arm(self, seconds: float) -> None:
        self._armed = True
        signal.setitimer(signal.ITIMER_REAL, max(seconds, 0.001), REFIRE_INTERVAL_S)

    def _disarm(self) -> None:
        self._armed = False
        signal.setitimer(signal.ITIMER_REAL, 0)

    def _on_alarm(self, signum: int, frame: FrameType | None) -> None:
        if self._armed:
            raise TimeLimitExceeded("the episode's code-time budget is spent")


def bare_execute(code: str, namespace: dict[str, Any]) -> check.ExecResult:
    """Run `code` with the real builtins and numpy, no check: the friendly layer off.

    Only tests use it, to show that the process and kernel layers hold by themselves
    (in a code process) and what an attack reaches without them (in-process).
    """
    namespace["__builtins__"] = builtins
    try:
        exec(compile(code, check.SANDBOX_FILENAME, "exec"), namespace)
    except TimeLimitExceeded:
        raise
    except BaseException as exc:
        return check.ExecResult("code_error", check.describe(exc))
    return check.ExecResult("completed")


def run_child(channel: socket.socket, *, checks: bool, hello: dict[str, Any]) -> None:
    """The code process's whole life after confinement: greet, serve, exit.

    No warm-up program first: running one in the spare took its copy-on-write faults off
    the episode's clock but cost about 1 ms of CPU per episode (docs/sandbox.md), and a
    many-in-flight run is bound by CPU.
    """
    wire.send(channel, {"op": "hello", **hello})
    Runtime(channel, checks=checks).serve()
    channel.close()
    os._exit(0)

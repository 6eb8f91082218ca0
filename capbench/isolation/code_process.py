"""The worker's side of running model code: one code process per episode, a budget, checks.

`open_code(functions, budget_s)` gives a strategy the `CodeRunner` of its episode. The
default, `CodeProcess`, forks a fresh process from the worker's zygote
(`capbench.isolation.zygote`) that holds nothing and is confined by the kernel; every name
model code may call (`functions`: the robot API, nested LMPs) stays in the worker and is
reached by message. The worker validates each call's arguments (plain data, finite
numbers, bounded strings) before running it, answers with plain data, counts the
seconds the code process runs (not the seconds it waits on the worker) against one
budget per episode, and kills it at the budget, on a crash, on an oversized or malformed
message. Any of those ends the episode's code for good (`CodeProcessFailure`):
`timeout` or `code_error`, with the reason. `InProcessCode` runs code in the worker
itself with no layer at all; tests use it to show what an attack reaches without
isolation.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Literal, NoReturn, Protocol

import numpy

from capbench.core.errors import CodeProcessFailure, PolicyFailure
from capbench.isolation import wire
from capbench.isolation.check import MAX_ERROR_CHARS, MAX_OUTPUT_CHARS, ExecResult

DEFAULT_BUDGET_S = 20.0
# The friendly in-process timer fires at the budget; the kill follows this much later.
KILL_GRACE_S = 1.0
HELLO_TIMEOUT_S = 30.0
MAX_ARG_CHARS = 20_000
_STATUSES = frozenset({"completed", "code_error", "rejected", "timeout"})


class CodeRunner(Protocol):
    """Runs an episode's model code; the code sees `names` (callables of the worker)."""

    functions: dict[str, Callable[..., Any]]

    def run(self, code: str, *, names: Collection[str], variables: Mapping[str, Any] | None = None,
            returns: Sequence[str] = (), export: Sequence[str] = ()) -> ExecResult:
        """Run `code` in a fresh namespace holding `names`, the exported functions and
        `variables`; give back `returns` (plain data) and keep `export` (functions it
        defines) for every later run of the episode."""
        ...

    def close(self) -> None: ...


def _finite(value: Any, where: str) -> None:
    """Refuse non-finite numbers and huge strings anywhere in a call's arguments."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: arguments must be finite numbers, got {value}")
    if isinstance(value, numpy.ndarray) and value.dtype.kind == "f" and not numpy.isfinite(
            value).all():
        raise ValueError(f"{where}: arguments must be finite numbers")
    if isinstance(value, str) and len(value) > MAX_ARG_CHARS:
        raise ValueError(f"{where}: a string argument of {len(value):,} characters is above "
                         f"the {MAX_ARG_CHARS:,}-character limit")
    if isinstance(value, (list, tuple)):
        for item in value:
            _finite(item, where)
    if isinstance(value, dict):
        for key, item in value.items():
            _finite(key, where)
            _finite(item, where)


def worker_functions(names: Mapping[str, Callable[..., Any]]) -> dict[str, Callable[..., Any]]:
    """The names model code reaches by message: the callables, without `np` (the code
    process has its own numpy)."""
    return {k: v for k, v in names.items() if callable(v) and k != "np"}


class CodeProcess:
    """The episode's code process, seen from the worker."""

    def __init__(self, functions: Mapping[str, Callable[..., Any]], *, budget_s: float,
                 checks: bool = True, seccomp: bool = True, namespaces: bool = True) -> None:
        """`checks`, `seccomp`, `namespaces` off are for tests that show each layer's worth."""
        from capbench.isolation.zygote import fork

        self.functions = worker_functions(functions)
        self.budget_s = budget_s
        self.used_s = 0.0
        self.failure: CodeProcessFailure | None = None
        self._allowed: list[frozenset[str]] = []
        self._runs = 0
        self._process = fork({
            "checks": checks, "seccomp": seccomp, "namespaces": namespaces,
            "cpu_s": math.ceil(budget_s + KILL_GRACE_S) + 1,
        })
        self._sock = self._process.sock
        self._sock.settimeout(HELLO_TIMEOUT_S)
        try:
            hello = wire.receive(self._sock)
        except (OSError, EOFError, ValueError) as exc:
            self._process.close()
            raise RuntimeError(f"the code process did not start: {exc}") from None
        self.layers: dict[str, Any] = dict(hello.get("layers", {}))
        self.pid = int(hello.get("pid", self._process.pid))

    @property
    def left_s(self) -> float:
        return self.budget_s - self.used_s

    def run(self, code: str, *, names: Collection[str], variables: Mapping[str, Any] | None = None,
            returns: Sequence[str] = (), export: Sequence[str] = ()) -> ExecResult:
        if self.failure is not None:
            raise self.failure
        unknown = set(names) - set(self.functions)
        if unknown:
            raise ValueError(f"no worker function named {sorted(unknown)}")
        self._runs += 1
        self._send({"op": "exec", "ns": f"run{self._runs}", "code": code, "names": sorted(names),
                    "vars": wire.encode(dict(variables or {})), "returns": list(returns),
                    "export": list(export)})
        self._allowed.append(frozenset(names))
        try:
            while True:
                message = self._receive()
                op = message.get("op")
                if op == "call":
                    self._answer(message)
                elif op == "done":
                    return self._result(message)
                elif op == "timeout":
                    self._fail("timeout", self._budget_text())
                else:
                    self._fail("code_error", f"the code process sent an unknown message {op!r}")
        finally:
            self._allowed.pop()

    def close(self) -> None:
        self._process.close()

    def _budget_text(self) -> str:
        return (f"the episode's model code ran past its {self.budget_s:g} s code-time budget "
                "(time waiting on the robot or the model excluded)")

    def _send(self, message: dict[str, Any]) -> None:
        message["budget_s"] = self.left_s
        try:
            wire.send(self._sock, message)
        except wire.ChannelClosed:
            self._fail("code_error", "the code process died")
        except OSError as exc:
            self._fail("code_error", f"the code process could not be reached ({exc})")

    def _receive(self) -> dict[str, Any]:
        """The next message, counting the wait as the code's time; kill at the budget."""
        started = time.monotonic()
        self._sock.settimeout(max(self.left_s, 0.0) + KILL_GRACE_S)
        try:
            return wire.receive(self._sock)
        except TimeoutError:
            self._fail("timeout", self._budget_text() + "; killed")
        except wire.ChannelClosed:
            self._fail("code_error", "the code process died (a crash, a memory limit or a "
                       "refused system call)")
        except wire.WireError as exc:
            self._fail("code_error", f"the code process broke the protocol: {exc}")
        finally:
            self.used_s += time.monotonic() - started

    def _fail(self, status: Literal["code_error", "timeout"], reason: str) -> NoReturn:
        self._process.kill()
        self.failure = CodeProcessFailure(status, reason)
        raise self.failure

    def _answer(self, message: dict[str, Any]) -> None:
        """Run one call of the code on the worker's side and send the plain-data answer."""
        name = message.get("fn")
        try:
            if not isinstance(name, str) or name not in self._allowed[-1]:
                raise NameError(f"name {name!r} is not defined")
            args, kwargs = wire.decode(message.get("args")), wire.decode(message.get("kwargs"))
            if not isinstance(args, list) or not isinstance(kwargs, dict) or not all(
                    isinstance(k, str) for k in kwargs):
                raise TypeError(f"{name}: malformed arguments")
            _finite(args, name)
            _finite(kwargs, name)
            value = self.functions[name](*args, **kwargs)
        except PolicyFailure:
            raise
        except wire.WireError as exc:
            self._fail("code_error", f"the code process broke the protocol: {exc}")
        except Exception as exc:
            self._send({"op": "raise", "type": type(exc).__name__,
                        "message": _capped(str(exc), MAX_ERROR_CHARS * 2)})
            return
        self._send({"op": "return", "value": wire.encode(value)})

    def _result(self, message: dict[str, Any]) -> ExecResult:
        status = message.get("status")
        if status not in _STATUSES:
            self._fail("code_error", f"the code process reported the status {status!r}")
        error = message.get("error")
        if status == "timeout":
            self._fail("timeout", self._budget_text() + (f": {error}" if error else ""))
        try:
            values = wire.decode(message.get("values", {"$d": []}))
        except wire.WireError as exc:
            self._fail("code_error", f"the code process broke the protocol: {exc}")
        if not isinstance(values, dict):
            self._fail("code_error", "the code process sent malformed values")
        return ExecResult(status=status,
                          error=None if error is None else _capped(str(error), MAX_ERROR_CHARS * 2),
                          output=_capped(str(message.get("output", "")), MAX_OUTPUT_CHARS + 40),
                          values=values)


def _capped(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


class InProcessCode:
    """Runs model code in this process, no check, no facade, no limit: no isolation at all.

    For tests only: it shows what an attack reaches when nothing stands in its way.
    """

    def __init__(self, functions: Mapping[str, Callable[..., Any]], *, budget_s: float) -> None:
        self.functions = worker_functions(functions)
        self.library: dict[str, Any] = {}
        self.layers: dict[str, Any] = {"process": False}

    def run(self, code: str, *, names: Collection[str], variables: Mapping[str, Any] | None = None,
            returns: Sequence[str] = (), export: Sequence[str] = ()) -> ExecResult:
        from capbench.isolation.child import bare_execute

        namespace = {**{n: self.functions[n] for n in names}, **self.library,
                     **dict(variables or {}), "np": numpy}
        result = bare_execute(code, namespace)
        if result.status != "completed":
            return result
        missing = [n for n in export if not callable(namespace.get(n))]
        if missing:
            return ExecResult("code_error", f"the code does not define {missing[0]}()")
        self.library.update({n: namespace[n] for n in export})
        return ExecResult("completed", values={n: namespace[n] for n in returns if n in namespace})

    def close(self) -> None:
        """Nothing to release."""


def probe_layers() -> dict[str, bool | str]:
    """Which isolation layers a code process gets on this machine (for the manifest)."""
    try:  # an episode's settings: the zygote's spare then serves the first episode
        process = CodeProcess({}, budget_s=DEFAULT_BUDGET_S)
    except (OSError, RuntimeError) as exc:
        return {"process": False, "note": f"no code process could start: {exc}"}
    process.close()
    return {k: v for k, v in process.layers.items() if isinstance(v, (bool, str))}


RunnerFactory = Callable[[Mapping[str, Callable[..., Any]], float], CodeRunner]
_FACTORY: contextvars.ContextVar[RunnerFactory | None] = contextvars.ContextVar(
    "capbench_code_runner", default=None)
_OPEN: contextvars.ContextVar[list[CodeRunner] | None] = contextvars.ContextVar(
    "capbench_open_code_runners", default=None)


class _StartedEarly:
    """A code runner whose process starts in the background, ready when code first runs.

    A model episode opens its runner just before its first model call, which takes
    seconds: the fork and confinement happen while the model thinks, off the episode's
    path, instead of before the call or after the answer.
    """

    def __init__(self, start: Callable[[], CodeRunner],
                 functions: Mapping[str, Callable[..., Any]]) -> None:
        self._pending: Future[CodeRunner] = _STARTER.submit(start)
        self._runner: CodeRunner | None = None
        self.functions = worker_functions(functions)

    def run(self, code: str, *, names: Collection[str], variables: Mapping[str, Any] | None = None,
            returns: Sequence[str] = (), export: Sequence[str] = ()) -> ExecResult:
        if self._runner is None:
            self._runner = self._pending.result()  # a failed start raises here
            self._runner.functions = self.functions  # with any added since (nested LMPs)
        return self._runner.run(code, names=names, variables=variables, returns=returns,
                                export=export)

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a start that failed has nothing to close
            self._pending.result().close()


# Starts code processes for `_StartedEarly`; a zygote forks one at a time anyway.
_STARTER = ThreadPoolExecutor(max_workers=4, thread_name_prefix="code-start")


def open_code(functions: Mapping[str, Callable[..., Any]], budget_s: float | None) -> CodeRunner:
    """The code runner of one episode: a fresh code process (starting in the background
    now) unless a test chose otherwise.

    Inside `episode_code()` it is closed when the episode ends.
    """
    budget = DEFAULT_BUDGET_S if budget_s is None else budget_s
    factory = _FACTORY.get()

    def start() -> CodeRunner:
        return factory(functions, budget) if factory else CodeProcess(functions, budget_s=budget)

    runner = _StartedEarly(start, functions)
    opened = _OPEN.get()
    if opened is not None:
        opened.append(runner)
    return runner


@contextlib.contextmanager
def episode_code() -> Iterator[list[CodeRunner]]:
    """Close every code runner opened inside (one episode): nothing outlives it."""
    opened: list[CodeRunner] = []
    token = _OPEN.set(opened)
    try:
        yield opened
    finally:
        _OPEN.reset(token)
        for runner in opened:
            runner.close()


@contextlib.contextmanager
def use_runner(factory: RunnerFactory) -> Iterator[None]:
    """Run code opened inside with `factory` (tests: `InProcessCode`, layers switched off)."""
    token = _FACTORY.set(factory)
    try:
        yield
    finally:
        _FACTORY.reset(token)

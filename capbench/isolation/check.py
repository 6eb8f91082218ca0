"""The friendly first layer for model-written code: clear refusals, a restricted run.

Not the security boundary: that is the code process (`capbench.isolation.code_process`),
which holds nothing and is confined by the kernel (docs/sandbox.md). This layer exists so
that a model learns at once, with a line number, why its code was refused:

1. `check_code` parses the code and refuses imports, dunder and private names,
   reflection builtins (`eval`, `getattr`, `type`, ...) also as keys (`d["__import__"]`),
   attribute assignment, classes, async code and `finally` blocks that swallow errors.
   Every read of an attribute meets one rule, `attribute_problems`, whatever the syntax
   (`x.name`, a `match` class pattern's keywords, a `str.format` template's fields): no
   dunder, private, frame, code, reflection, file or raw-memory names, no numpy array
   method outside the facade's allowlist, and `.format` only on a checked literal.
2. `execute` runs what passed with a builtins whitelist and the numpy facade
   (`capbench.isolation.safe_numpy`), optionally under an in-process time limit.
"""

from __future__ import annotations

import ast
import builtins
import dataclasses
import string
import threading
from _string import formatter_field_name_split  # how str.format splits "0.a[b]"
from collections.abc import Mapping
from dataclasses import dataclass
from types import CodeType, ModuleType
from typing import Any, Literal

import numpy

from capbench.core.errors import SandboxRejection
from capbench.isolation.limits import TimeLimit, TimeLimitExceeded
from capbench.isolation.modeltext import ModelTextError, parse_python
from capbench.isolation.safe_numpy import IO_AND_MEMORY_NAMES, REFUSED_ARRAY_ATTRIBUTES, SAFE_NP

# "completed": the code ran to its end (the checker decides success);
# "code_error": it raised; "rejected": the sandbox refused it; "timeout": it ran too long.
PolicyStatus = Literal["completed", "code_error", "rejected", "timeout"]

# Frames of generated code are recognised by this filename (line numbers, time limit).
SANDBOX_FILENAME = "<generated code>"
MAX_OUTPUT_CHARS = 20_000
MAX_ERROR_CHARS = 500
MAX_REPORTED_PROBLEMS = 5
# CaP's shapely names (its `from shapely.geometry import *` and `from shapely.affinity
# import *`), each offered or refused by `capbench.isolation.safe_shapely`, which checks
# this list against itself and the installed shapely as it loads. Named here so that a
# process that only reads model code (the runner, a worker) need not import shapely:
# 20-30 ms of its start-up; code processes bind them (`_prepare`).
SHAPELY_GLOBALS: frozenset[str] = frozenset({
    "Point", "LineString", "LinearRing", "Polygon", "MultiPoint", "MultiLineString",
    "MultiPolygon", "GeometryCollection", "box", "affine_transform", "rotate", "scale",
    "skew", "translate", "CAP_STYLE", "JOIN_STYLE", "mapping", "shape",
})
# Globals every run gets besides the builtins: the numpy facade and CaP's shapely names.
PROVIDED_NAMES: frozenset[str] = frozenset({"np", *SHAPELY_GLOBALS})

SAFE_BUILTIN_FUNCTIONS: tuple[str, ...] = (
    "abs", "all", "any", "bool", "dict", "divmod", "enumerate", "filter", "float",
    "frozenset", "int", "isinstance", "iter", "len", "list", "map", "max", "min", "next",
    "range", "repr", "reversed", "round", "set", "sorted", "str", "sum", "tuple", "zip",
)
SAFE_EXCEPTIONS: tuple[str, ...] = (
    "ArithmeticError", "AssertionError", "AttributeError", "Exception", "IndexError",
    "KeyError", "LookupError", "NameError", "NotImplementedError", "OverflowError",
    "RuntimeError", "StopIteration", "TypeError", "ValueError", "ZeroDivisionError",
)
# What a bare `except:` is rewritten to catch; a dunder, so code can neither name nor rebind it.
BARE_EXCEPT_NAME = "__sandbox_exception__"
_FORMATTER = string.Formatter()

# Builtins that would hand the code the interpreter itself; most are absent from the
# whitelist anyway, refusing the name says why. The BaseException family is refused so
# that code cannot catch the sandbox's timeout (a BaseException) and loop on.
FORBIDDEN_NAMES: frozenset[str] = frozenset({
    "exec", "eval", "compile", "open", "getattr", "setattr", "delattr", "hasattr", "globals",
    "locals", "vars", "dir", "input", "breakpoint", "help", "memoryview", "type", "super",
    "object", "exit", "quit", "copyright", "credits", "license", "classmethod",
    "staticmethod", "property", "BaseException", "SystemExit", "KeyboardInterrupt",
    "GeneratorExit",
})
# Frames (`gi_frame`, `f_back`, `tb_frame`, ...) and code objects lead back to real globals;
# `mro` leads to `object` and `BaseException`. "_" covers dunders and private API state.
FORBIDDEN_ATTRIBUTE_PREFIXES: tuple[str, ...] = ("_", "gi_", "cr_", "ag_", "tb_", "f_", "co_")
FORBIDDEN_ATTRIBUTES: frozenset[str] = IO_AND_MEMORY_NAMES | {"mro"}
_FORMAT_METHODS = frozenset({"format", "format_map"})


@dataclass(frozen=True)
class ExecResult:
    """What running generated code came to.

    `output` is its captured, capped `print` text; `values` the variables the caller asked
    back (plain data, e.g. an LMP's `ret_val`).
    """

    status: PolicyStatus
    error: str | None = None
    output: str = ""
    values: Mapping[str, Any] = dataclasses.field(default_factory=dict)


class SandboxSyntaxError(SandboxRejection):
    """Raised by `check_code` when the code does not compile; `execute` calls it a code error."""


def check_code(code: str) -> None:
    """Refuse code that could reach outside the sandbox.

    Raises `SandboxRejection` listing each refused construct with its line number, or
    `SandboxSyntaxError` (a subclass) when the code does not compile.
    """
    _compile(code)


def _compile(code: str) -> CodeType:
    """The checked code object; size and depth are bounded by `modeltext.parse_python`."""
    try:
        tree = parse_python(code, filename=SANDBOX_FILENAME)
    except ModelTextError as exc:
        if exc.limit:
            raise SandboxRejection(exc.reason) from None
        raise SandboxSyntaxError(exc.reason) from None
    problems = _problems(tree)
    if problems:
        raise SandboxRejection(_summary(problems))
    try:
        return compile(_BareExceptRewriter().visit(tree), SANDBOX_FILENAME, "exec")
    except SyntaxError as exc:  # what only the compiler checks (`return` outside a function)
        line = f" (line {exc.lineno})" if exc.lineno else ""
        raise SandboxSyntaxError(f"SyntaxError: {exc.msg}{line}") from None
    except (RecursionError, MemoryError):  # the depth bound makes this the compiler's limit
        raise SandboxRejection("the code is too complex to compile") from None


Problem = tuple[int, str]


def _problems(tree: ast.Module) -> list[Problem]:
    found: list[Problem] = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        found.extend((line, message) for message in _node_problems(node))
        if isinstance(node, (ast.Try, ast.TryStar)):
            found.extend(
                (stmt.lineno, f"`{type(stmt).__name__.lower()}` inside `finally` is not "
                 "allowed (it would swallow errors)")
                for stmt in _finally_escapes(node.finalbody, in_loop=False)
            )
    return sorted(set(found))


def _node_problems(node: ast.AST) -> list[str]:
    """Why one node is refused (usually nothing)."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        return ["imports are not allowed (numpy is already available as `np`, and "
                "shapely's geometry and affinity names as in CaP: `LineString`, `rotate`, ...)"]
    if isinstance(node, ast.ClassDef):
        return ["class definitions are not allowed"]
    if isinstance(node, (ast.AsyncFunctionDef, ast.Await, ast.AsyncFor, ast.AsyncWith)):
        return ["async code is not allowed"]
    if isinstance(node, ast.Name):
        return _name_problems(node.id, binds=not isinstance(node.ctx, ast.Load))
    if isinstance(node, ast.Attribute):
        return _attribute_problems(node)
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return _string_problems(node.value)
    if isinstance(node, ast.MatchClass):
        return [f"the class pattern's `{attr}=` reads an attribute: {p}"
                for attr in node.kwd_attrs for p in attribute_problems(attr)]
    names = _bound_names(node)
    return [p for name in names for p in _name_problems(name, binds=True)]


def _bound_names(node: ast.AST) -> list[str]:
    """Identifiers a statement or pattern binds, other than plain `ast.Name` targets."""
    if isinstance(node, ast.FunctionDef):
        return [node.name]
    if isinstance(node, ast.arg):
        return [node.arg]
    if isinstance(node, (ast.Global, ast.Nonlocal)):
        return list(node.names)
    if isinstance(node, (ast.ExceptHandler, ast.MatchAs, ast.MatchStar)):
        return [node.name] if node.name else []
    if isinstance(node, ast.MatchMapping):
        return [node.rest] if node.rest else []
    return []


def _name_problems(name: str, *, binds: bool) -> list[str]:
    if name.startswith("__"):
        return [f"the name `{name}` is not allowed (dunder names are refused)"]
    if name in FORBIDDEN_NAMES:
        return [f"`{name}` is not available in the sandbox"]
    if binds and name in SAFE_EXCEPTIONS:
        return [f"rebinding the exception class `{name}` is not allowed"]
    return []


def _string_problems(text: str) -> list[str]:
    """`d["__import__"]`, `vars(x)["eval"]`: a forbidden name reached as a key."""
    reason = _key_reason(text)
    return [] if reason is None else [f"the string {text!r} is not allowed ({reason})"]


def _key_reason(text: str) -> str | None:
    if text.startswith("__") and text.endswith("__") and text.strip("_").isidentifier():
        return "dunder names are refused"
    if text in FORBIDDEN_NAMES:
        return "it names a refused builtin"
    return None


def attribute_problems(name: str, receiver: ast.expr | None = None) -> list[str]:
    """The one rule for reading an attribute, whatever the syntax reads it with.

    `x.name` (f-strings' included), a `match` class pattern's `C(name=p)` and a
    `str.format` field's `{0.name}` all come here. `receiver` is the expression the
    attribute is read from, None where the syntax does not show it (patterns, fields).
    Positional class patterns read the names in `C.__match_args__`; no type code can
    name defines one (tests/isolation/test_attribute_rule.py checks).
    """
    if name in _FORMAT_METHODS and isinstance(receiver, ast.Constant) \
            and isinstance(receiver.value, str):
        return _template_problems(receiver.value)
    reason = _attribute_reason(name)
    return [] if reason is None else [f"the attribute `.{name}` is not allowed ({reason})"]


def _attribute_reason(name: str) -> str | None:
    if name in FORBIDDEN_NAMES:
        return "it names a refused builtin"
    if name.startswith(FORBIDDEN_ATTRIBUTE_PREFIXES):
        return "private, dunder, frame and code attributes are refused"
    if name in FORBIDDEN_ATTRIBUTES:
        return "it reaches files, raw memory or the interpreter"
    if name in REFUSED_ARRAY_ATTRIBUTES:
        return ("numpy arrays offer only methods that cannot free, reallocate, alias or "
                "expose their memory")
    if name in _FORMAT_METHODS:
        # str.format reads its fields' attributes and keys itself, out of the AST's
        # sight: only a literal template can be checked, field by field.
        return "string formatting is only allowed on a string literal; use an f-string"
    return None


def _attribute_problems(node: ast.Attribute) -> list[str]:
    problems = attribute_problems(node.attr, node.value)
    if not isinstance(node.ctx, ast.Load):
        problems.append(f"assigning or deleting attributes (`.{node.attr}`) is not allowed")
    return problems


def _template_problems(template: str) -> list[str]:
    """What a literal `str.format` template's fields read (nested specs included)."""
    try:
        parsed = list(_FORMATTER.parse(template))
        problems: list[str] = []
        for _text, field, spec, _conversion in parsed:
            if field is not None:
                problems += [f"the format field `{{{field}}}` {p}" for p in _field_problems(field)]
            if spec:
                problems += _template_problems(spec)
    except ValueError as exc:
        return [f"malformed format string: {exc}"]
    return problems


def _field_problems(field: str) -> list[str]:
    """What `{field}` reads, split as `str.format` itself splits it: a key or index
    first, then `.attr` and `[key]` parts, each judged like the same read in code."""
    first, rest = formatter_field_name_split(field)
    parts = [(False, first), *rest]
    problems = []
    for is_attr, key in parts:
        reason = (_attribute_reason(key) if is_attr
                  else _key_reason(key) if isinstance(key, str) else None)
        if reason is not None:
            what = f"the attribute `.{key}`" if is_attr else f"the key {key!r}"
            problems.append(f"reads {what}, which is not allowed ({reason})")
    return problems


def _finally_escapes(body: list[ast.stmt], *, in_loop: bool) -> list[ast.stmt]:
    """`return`, and `break`/`continue` leaving the `finally`, which discard a pending error."""
    escapes: list[ast.stmt] = []
    for stmt in body:
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        if isinstance(stmt, ast.Return) or (
            isinstance(stmt, (ast.Break, ast.Continue)) and not in_loop
        ):
            escapes.append(stmt)
        elif isinstance(stmt, (ast.For, ast.AsyncFor, ast.While)):
            escapes += _finally_escapes(stmt.body, in_loop=True)
            escapes += _finally_escapes(stmt.orelse, in_loop=in_loop)
        else:
            for field in ("body", "orelse", "finalbody", "handlers", "cases"):
                for child in getattr(stmt, field, []):
                    inner = child.body if isinstance(child, (ast.excepthandler, ast.match_case)) \
                        else [child]
                    escapes += _finally_escapes(inner, in_loop=in_loop)
    return escapes


def _summary(problems: list[Problem]) -> str:
    shown = "; ".join(f"line {line}: {message}" for line, message in
                      problems[:MAX_REPORTED_PROBLEMS])
    more = len(problems) - MAX_REPORTED_PROBLEMS
    return shown + (f"; and {more} more" if more > 0 else "")


class _BareExceptRewriter(ast.NodeTransformer):
    """`except:` would catch the sandbox's timeout; make it `except Exception:`.

    The name used is a dunder only the builtins table defines, so code cannot rebind it.
    """

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> ast.ExceptHandler:
        self.generic_visit(node)
        if node.type is None:
            node.type = ast.copy_location(ast.Name(id=BARE_EXCEPT_NAME, ctx=ast.Load()), node)
        return node


class _Output:
    """`print` text of one `execute` call, capped so a flood cannot fill memory."""

    def __init__(self) -> None:
        self._parts: list[str] = []
        self._room = MAX_OUTPUT_CHARS
        self.truncated = False

    @property
    def full(self) -> bool:
        return self._room <= 0

    def write(self, text: str) -> None:
        piece = text[:self._room]
        self._parts.append(piece)
        self._room -= len(piece)
        self.truncated = self.truncated or len(piece) < len(text)

    def text(self) -> str:
        return "".join(self._parts) + ("\n[output truncated]" if self.truncated else "")


class _ThreadState(threading.local):
    """The `execute` calls running on this thread, outermost first."""

    def __init__(self) -> None:
        self.limit: TimeLimit | None = None  # the outermost call's
        self.outputs: list[_Output] = []


_STATE = _ThreadState()


def _print(*values: object, sep: str | None = " ", end: str | None = "\n") -> None:
    """`print` for generated code: into the running `execute`'s capped output, never a file."""
    if not _STATE.outputs or _STATE.outputs[-1].full:
        return
    sep = " " if sep is None else sep
    end = "\n" if end is None else end
    if not isinstance(sep, str) or not isinstance(end, str):
        raise TypeError("print: sep and end must be strings")
    _STATE.outputs[-1].write(sep.join(str(value) for value in values) + end)


def _numpy_internal_import(name: str, globals: Any = None, locals: Any = None,
                           fromlist: Any = (), level: int = 0) -> ModuleType:
    """`__import__` for numpy's C code, which imports helpers lazily (`a.mean()` loads
    `numpy._core._methods`) through the builtins of the calling frame: the sandbox's.
    Generated code cannot name it (dunder), and it imports nothing outside numpy."""
    if level != 0 or not (name == "numpy" or name.startswith("numpy.")):
        raise ImportError(f"importing {name!r} is not allowed in the sandbox")
    return builtins.__import__(name, globals, locals, fromlist, level)


def safe_builtins() -> dict[str, object]:
    """A fresh builtins table for one run: the whitelist, the exceptions and a capturing print."""
    table: dict[str, object] = {
        name: getattr(builtins, name) for name in SAFE_BUILTIN_FUNCTIONS + SAFE_EXCEPTIONS
    }
    table.update({"True": True, "False": False, "None": None, "print": _print,
                  BARE_EXCEPT_NAME: Exception, "__import__": _numpy_internal_import})
    return table


def execute(code: str, namespace: dict[str, Any], *,
            time_limit_s: float | None = None) -> ExecResult:
    """Check and run `code` with `namespace` as its globals.

    Definitions and variables land in `namespace` (CaP's LMPs read `ret_val`). Calls nest:
    code may call an API function that itself calls `execute`; only the outermost call
    owns the time limit (an inner `time_limit_s` is ignored) and its timeout propagates
    through inner calls, so API code between them must let BaseException pass.
    Exceptions from the code become "code_error"; a real Ctrl-C (SIGINT) is re-raised,
    a KeyboardInterrupt raised any other way is a code error.
    """
    if time_limit_s is not None and not time_limit_s > 0:
        raise ValueError(f"time_limit_s must be positive, got {time_limit_s}")
    try:
        compiled = _compile(code)
    except SandboxSyntaxError as exc:
        return ExecResult("code_error", str(exc))
    except SandboxRejection as exc:
        return ExecResult("rejected", str(exc))
    _prepare(namespace)
    outermost = _STATE.limit is None
    if outermost:
        _STATE.limit = TimeLimit(time_limit_s, SANDBOX_FILENAME)
    output = _Output()
    _STATE.outputs.append(output)
    try:
        return _run(compiled, namespace, _STATE.limit if outermost else None, output)
    finally:
        _STATE.outputs.pop()
        if outermost:
            _STATE.limit = None


def _run(compiled: CodeType, namespace: dict[str, Any], limit: TimeLimit | None,
         output: _Output) -> ExecResult:
    """Exec under `limit` (None in nested calls, whose outermost call holds it)."""
    try:
        try:
            if limit is not None:
                limit.start()
            exec(compiled, namespace)
        finally:
            if limit is not None:
                limit.stop()
    except TimeLimitExceeded as exc:
        if limit is None:
            raise
        limit.stop()  # again: the first stop may have been interrupted by the timer
        return ExecResult("timeout", f"{_timeout_text(limit)}{_at_line(exc)}", output.text())
    except BaseException as exc:
        if limit is not None:
            limit.stop()
        owner = _STATE.limit
        if owner is not None and owner.user_interrupted:
            raise
        return ExecResult("code_error", describe(exc), output.text())
    if limit is not None and limit.expired:
        return ExecResult("timeout", f"{_timeout_text(limit)} (the code caught the timeout "
                          "and went on)", output.text())
    return ExecResult("completed", None, output.text())


def _prepare(namespace: dict[str, Any]) -> None:
    """Install the builtins whitelist, the numpy facade and the shapely names (unless the
    code rebound one); refuse any other module."""
    for key, value in list(namespace.items()):
        if value is numpy:
            namespace[key] = SAFE_NP
        elif isinstance(value, ModuleType):
            raise ValueError(f"namespace[{key!r}] is the module {value.__name__}; generated "
                             "code may only see the robot API and `np`")
    from capbench.isolation.safe_shapely import SHAPELY_NAMES  # loaded: the zygote warmed it

    namespace["__builtins__"] = safe_builtins()
    for name, value in SHAPELY_NAMES.items():
        namespace.setdefault(name, value)


def _timeout_text(limit: TimeLimit) -> str:
    if limit.seconds is None:
        return "the episode's code-time budget is spent"
    return f"timed out after {limit.seconds:g} s"


def describe(exc: BaseException) -> str:
    """`Type: message (line N)`, capped: how an exception of model code is reported."""
    try:
        text = " ".join(str(exc).split())
    except Exception:  # a broken __str__ must not break the report
        text = ""
    if len(text) > MAX_ERROR_CHARS:
        text = text[:MAX_ERROR_CHARS] + "..."
    head = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return head + _at_line(exc)


def _at_line(exc: BaseException) -> str:
    """' (line N)' for the innermost line of generated code in the traceback."""
    line = None
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == SANDBOX_FILENAME:
            line = tb.tb_lineno
        tb = tb.tb_next
    return f" (line {line})" if line is not None else ""

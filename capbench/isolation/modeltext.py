"""Every parse of model text, and the limits that make each one total.

Whatever a model writes, the worker reads it through these functions: Python code
(`parse_python`, for fgen's call-site scan, helpers, parse expressions and the sandbox's
check), JSON (`loads_json` for tool-call arguments, `decode_json_at` for calls written in
text) and Python literals (`literal`). Each ends in a value or in `ModelTextError`, whose
message says what was wrong: too long, nested too deeply, not valid Unicode, not JSON,
not Python. Never a RecursionError, MemoryError, UnicodeError or a bare ValueError, so a
hostile answer is the policy's failure (`code_error`, `rejected` or an error the agent
reads), never capbench's (`infra_error`).

The limits, measured against what honest programs need (docs/sandbox.md): the oracle's
programs reach an AST depth of 12, the scripted stand-in's and the recorded real answers
10, their JSON arguments a depth of 3.

- Size, before parsing: at most `MAX_TEXT_CHARS` characters.
- Nesting, before parsing: JSON text may open at most `MAX_DEPTH` brackets inside each
  other (counted outside strings); Python's tokenizer refuses more than 200 nested brackets
  itself, and the parser's own recursion checks end what is still too complex for it.
- Depth, after parsing and before anything walks the result recursively (`ast.unparse`,
  `ast.NodeVisitor`, `compile`, `json.dumps`, `repr`): a tree or value deeper than
  `MAX_DEPTH` is refused, measured without recursion. A 2,000-term sum parses but is
  2,000 levels deep.
"""

from __future__ import annotations

import ast
import json
import re
from itertools import accumulate
from typing import Any, Literal, overload

MAX_TEXT_CHARS = 100_000
MAX_DEPTH = 50
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_STEP = {"[": 1, "{": 1, "]": -1, "}": -1}
Mode = Literal["exec", "eval"]


class ModelTextError(ValueError):
    """Model text that cannot be read; `limit` is True when it was too long or too deep
    (the sandbox refuses such code), False when it is malformed (a syntax error)."""

    def __init__(self, reason: str, *, limit: bool = False, lineno: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.limit = limit
        self.lineno = lineno


def check_size(text: str, what: str = "the text") -> None:
    """Refuse text that is not a string or is longer than `MAX_TEXT_CHARS`."""
    if not isinstance(text, str):
        raise ModelTextError(f"{what} is a {type(text).__name__}, not text")
    if len(text) > MAX_TEXT_CHARS:
        raise ModelTextError(f"{what} is {len(text):,} characters long; at most "
                             f"{MAX_TEXT_CHARS:,} are read", limit=True)


def _too_deep(what: str) -> ModelTextError:
    return ModelTextError(f"{what} is nested too deeply (more than {MAX_DEPTH} levels)",
                          limit=True)


@overload
def parse_python(text: str, *, mode: Literal["exec"] = "exec",
                 filename: str = "<model>") -> ast.Module: ...
@overload
def parse_python(text: str, *, mode: Literal["eval"],
                 filename: str = "<model>") -> ast.Expression: ...
def parse_python(text: str, *, mode: Mode = "exec", filename: str = "<model>") -> ast.AST:
    """The AST of `text`, at most `MAX_DEPTH` deep; `ModelTextError` otherwise."""
    what = "the code" if mode == "exec" else "the expression"
    check_size(text, what)
    try:
        tree = ast.parse(text, filename=filename, mode=mode)
    except SyntaxError as exc:
        line = f" (line {exc.lineno})" if exc.lineno else ""
        raise ModelTextError(f"SyntaxError: {exc.msg}{line}", lineno=exc.lineno) from None
    except UnicodeError as exc:  # a lone surrogate cannot be encoded for the parser
        raise ModelTextError(f"{what} is not valid Unicode ({exc.reason} at position "
                             f"{getattr(exc, 'start', '?')})") from None
    except ValueError as exc:  # null bytes, on Pythons that raise ValueError for them
        raise ModelTextError(f"SyntaxError: {exc}") from None
    except (RecursionError, MemoryError):
        raise _too_deep(what) from None
    if ast_depth(tree) > MAX_DEPTH:
        raise _too_deep(what)
    return tree


def ast_depth(tree: ast.AST, stop: int = MAX_DEPTH) -> int:
    """The depth of `tree`, counted level by level without recursion; stops past `stop`."""
    depth = 0
    level = [tree]
    while level and depth <= stop:
        depth += 1
        level = [child for node in level for child in ast.iter_child_nodes(node)]
    return depth


def value_depth(value: Any, stop: int = MAX_DEPTH) -> int:
    """The nesting depth of a JSON-like value (dicts, lists, tuples), without recursion."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if deepest > stop:
            return deepest
        if isinstance(item, dict):
            stack.extend((child, depth + 1) for child in item.values())
        elif isinstance(item, (list, tuple)):
            stack.extend((child, depth + 1) for child in item)
    return deepest


def json_nesting(text: str) -> int:
    """How deeply the brackets of JSON text nest, outside its strings, as a JSON parser
    would see them up to its first error (which comes at the latest where more brackets
    have closed than opened, so the running count is a sound bound)."""
    brackets = _NOT_BRACKET.sub("", _JSON_STRING.sub("", text))
    openers = brackets.count("[") + brackets.count("{")
    if openers <= MAX_DEPTH:
        return openers  # an upper bound, and the common case: no count needed
    return max(accumulate(_STEP[b] for b in brackets))


def _refuse_constant(name: str) -> Any:
    raise ModelTextError(f"{name} is not a JSON number")


def loads_json(text: str, what: str = "the JSON text") -> Any:
    """The JSON value of `text` (NaN and Infinity refused); `ModelTextError` otherwise."""
    check_size(text, what)
    if json_nesting(text) > MAX_DEPTH:
        raise _too_deep(what)
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except ModelTextError:
        raise
    except json.JSONDecodeError as exc:
        raise ModelTextError(f"{what} is not JSON ({exc})") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise ModelTextError(f"{what} is not usable JSON ({exc})") from None
    except (RecursionError, MemoryError):
        raise _too_deep(what) from None


_DECODER = json.JSONDecoder(parse_constant=_refuse_constant)


def decode_json_at(text: str, at: int) -> tuple[Any, int]:
    """(value, end) of the JSON value starting at `text[at]`, as `raw_decode` reads it
    from free text; `ModelTextError` when there is none or it is too deep.

    The text is bounded by size first; the decoder stops at the first character that does
    not belong to the value, so a nesting count of the whole text would bound nothing.
    Its recursion is caught as it happens and the value's depth checked after.
    """
    check_size(text, "the answer")
    try:
        value, end = _DECODER.raw_decode(text, at)
    except ModelTextError:
        raise
    except ValueError as exc:
        raise ModelTextError(f"no JSON value at {at} ({exc})") from None
    except (RecursionError, MemoryError):
        raise _too_deep("the JSON text") from None
    if value_depth(value) > MAX_DEPTH:
        raise _too_deep("the JSON text")
    return value, end


def literal(text: str, what: str = "the literal") -> Any:
    """The JSON data a Python literal in `text` denotes (`{'a': [1, 2]}`), refusing what
    JSON cannot carry (tuples as keys, sets, bytes, non-finite numbers)."""
    tree = parse_python(text, mode="eval")
    try:
        value = ast.literal_eval(tree)
        json.dumps(value, allow_nan=False)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as exc:
        raise ModelTextError(f"{what} is not plain data ({type(exc).__name__})") from None
    return value

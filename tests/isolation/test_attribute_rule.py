"""One rule for reading attributes: every syntax that reads one meets `attribute_problems`.

Each attack below works with the AST check switched off (the numpy facade and the builtins
whitelist still on, as in a code process before this rule): a `match` class pattern
hands code `str.format` on a template it chose, which reads closure cells and the real
builtins; the same pattern hands it `ndarray.resize`, after which a live view reads freed
heap memory; `tobytes` on an object array gives an object's address; a format field reads
through an object. With the check on, each is `rejected` with its reason, also in a code
process. Harmless reads through the same syntaxes still work.
"""

from __future__ import annotations

import ast
import multiprocessing
from collections.abc import Callable
from typing import Any

import numpy
import pytest

from capbench.isolation.check import (
    SANDBOX_FILENAME,
    attribute_problems,
    execute,
    safe_builtins,
)
from capbench.isolation.code_process import CodeProcess
from capbench.isolation.safe_numpy import (
    ARRAY_ATTRIBUTES,
    DTYPE_ATTRIBUTES,
    REFUSED_ARRAY_ATTRIBUTES,
    SAFE_NP,
)
from capbench.isolation.safe_shapely import GEOMETRY_ATTRIBUTES, SHAPELY_NAMES


def stub(name: str) -> Callable[..., Any]:
    """A robot-API function as a code process holds it: a closure over its name."""
    def call(*args: Any) -> Any:
        return (name, args)
    return call


def unchecked(code: str) -> dict[str, Any]:
    """`code` with the facade and the builtins whitelist but no AST check: the layer off."""
    namespace: dict[str, Any] = {"__builtins__": safe_builtins(), "np": SAFE_NP,
                                 "get_obj_pos": stub("get_obj_pos")}
    exec(compile(code, SANDBOX_FILENAME, "exec"), namespace)
    return namespace


MATCH_FORMAT = """\
template = "{0.__closure__} {0.__globals__[__builtins__][open]}"
match template:
    case str(format=f):
        shown = f(get_obj_pos)
"""
MATCH_RESIZE = """\
a = np.arange(64.0)
view = a[:]
before = view.tolist()
match a:
    case np.ndarray(resize=grow):
        grow(100000, refcheck=False)
after = view.tolist()
"""
OBJECT_ADDRESS = "raw = np.array([get_obj_pos, None]).tobytes()\n"
FORMAT_FIELD = 'shown = "{0.__globals__[__builtins__][eval]}".format(get_obj_pos)\n'


def _resize_in_a_fork() -> tuple[list[float], list[float]]:
    namespace = unchecked(MATCH_RESIZE)
    return namespace["before"], namespace["after"]


def test_a_class_pattern_reads_str_format_without_the_check() -> None:
    shown = unchecked(MATCH_FORMAT)["shown"]
    assert "<cell at" in shown and "<built-in function open>" in shown


def test_a_class_pattern_resizes_an_array_under_its_view_without_the_check() -> None:
    # In a fork: the view reads (and could write) memory the allocator took back.
    with multiprocessing.get_context("fork").Pool(1) as pool:
        before, after = pool.apply_async(_resize_in_a_fork).get(30)
    assert before == [float(i) for i in range(64)]
    assert after != before  # nothing wrote to the view: the allocator's own data shows


def test_tobytes_gives_an_object_address_without_the_check() -> None:
    namespace = unchecked(OBJECT_ADDRESS)
    assert int.from_bytes(namespace["raw"][:8], "little") == id(namespace["get_obj_pos"])


def test_a_format_field_reads_through_its_argument_without_the_check() -> None:
    assert "<built-in function eval>" in unchecked(FORMAT_FIELD)["shown"]


REFUSED = {
    MATCH_FORMAT: "the class pattern's `format=` reads an attribute",
    MATCH_RESIZE: "the class pattern's `resize=` reads an attribute: the attribute `.resize`",
    OBJECT_ADDRESS: "the attribute `.tobytes` is not allowed",
    FORMAT_FIELD: "the format field `{0.__globals__[__builtins__][eval]}` reads the attribute "
                  "`.__globals__`",
}


@pytest.mark.parametrize("code", list(REFUSED), ids=["match_format", "match_resize",
                                                     "object_address", "format_field"])
def test_each_attack_is_refused_with_its_reason(code: str) -> None:
    result = execute(code, {"np": numpy, "get_obj_pos": stub("get_obj_pos")})
    assert result.status == "rejected" and REFUSED[code] in (result.error or ""), result.error


def test_the_attacks_are_refused_in_a_code_process() -> None:
    process = CodeProcess({"get_obj_pos": lambda name: [0.0, 0.0]}, budget_s=5.0)
    try:
        results = [process.run(code, names=["get_obj_pos"]) for code in REFUSED]
    finally:
        process.close()
    assert [r.status for r in results] == ["rejected"] * len(REFUSED)


HARMLESS = """\
a = np.arange(6.0).reshape(2, 3)
match a:
    case np.ndarray(shape=(2, n), dtype=kind):
        shape_text = f"{n} {kind}"
match 3:
    case int(real=r):
        real = r
fields = "{0.shape} {0[1][2]} {1[k]} {x.real}".format(a, {"k": "v"}, x=2)
halves = "a b".partition(" ")
"""


def test_harmless_reads_through_the_same_syntaxes_still_work() -> None:
    namespace: dict[str, Any] = {"np": numpy}
    result = execute(HARMLESS, namespace)
    assert result.status == "completed", result.error
    assert (namespace["shape_text"], namespace["real"]) == ("3 float64", 3)
    assert namespace["fields"] == "(2, 3) 5.0 v 2" and namespace["halves"] == ("a", " ", "b")


def test_every_public_attribute_of_an_array_is_listed_or_refused() -> None:
    array, scalar = numpy.zeros(2), numpy.float64(1.0)
    names = {n for obj in (array, scalar, array.dtype) for n in dir(obj) if not n.startswith("_")}
    for name in names - ARRAY_ATTRIBUTES - DTYPE_ATTRIBUTES - set(dir(float)):
        assert attribute_problems(name), name
    assert {"resize", "view", "setflags", "flags", "base", "data", "ctypes", "tobytes",
            "getfield", "setfield", "strides"} <= REFUSED_ARRAY_ATTRIBUTES
    assert not REFUSED_ARRAY_ATTRIBUTES & (ARRAY_ATTRIBUTES | DTYPE_ATTRIBUTES)


def _nameable_types() -> list[type]:
    members = list(safe_builtins().values()) + [getattr(SAFE_NP, n) for n in dir(SAFE_NP)]
    members += [getattr(SAFE_NP.linalg, n) for n in dir(SAFE_NP.linalg)]
    members += list(SHAPELY_NAMES.values())
    return [m for m in members if isinstance(m, type)]


def test_positional_class_patterns_read_no_attribute_the_rule_refuses() -> None:
    types = _nameable_types()
    assert len(types) > 30
    for cls in types:
        for name in getattr(cls, "__match_args__", ()):
            assert not attribute_problems(name), (cls, name)


def test_the_rule_leaves_the_facades_and_the_builtin_types_alone() -> None:
    for name in [*dir(SAFE_NP), *GEOMETRY_ATTRIBUTES]:
        assert not attribute_problems(name), name
    literal = ast.Constant("{0}")
    for cls in (str, bytes, list, dict, set, frozenset, tuple, int, float, complex, range):
        for name in (n for n in dir(cls) if not n.startswith("_")):
            assert not attribute_problems(name, literal), (cls, name)

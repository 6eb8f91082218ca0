"""The shapely facade: CaP's geometry and affinity names work, and hand out only plain
data and facades; what raw shapely would hand out (an `array.array` and its address, WKB
bytes, geometries that take any object) does not reach model code."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
import shapely.geometry

from capbench.isolation import safe_shapely
from capbench.isolation.check import execute
from capbench.isolation.code_process import CodeProcess
from capbench.isolation.safe_shapely import SHAPELY_NAMES, WARM_UP, Geometry
from capbench.policy.lmp import undefined_calls

PLAIN = (bool, int, float, str, type(None), np.bool_, np.integer, np.floating)


def run(code: str) -> dict[str, Any]:
    namespace: dict[str, Any] = {"np": np}
    result = execute(code, namespace)
    assert result.status == "completed", result.error
    return namespace


def failure(code: str) -> str:
    result = execute(code, {"np": np})
    assert result.status != "completed", code
    return f"{result.status}: {result.error}"


def handed_out(value: object) -> list[type]:
    """Every type found in `value`, walking tuples, lists and numeric arrays."""
    if isinstance(value, (tuple, list)):
        return [t for part in value for t in handed_out(part)]
    if isinstance(value, np.ndarray):
        assert value.dtype.kind in "biuf", value.dtype
        return [np.ndarray]
    return [type(value)]


def test_every_offered_name_property_and_method_gives_plain_data_or_facades() -> None:
    namespace = run(WARM_UP)
    types = set(handed_out([namespace["shapes"], namespace["moved"], namespace["seen"]]))
    assert types <= {*PLAIN, np.ndarray, Geometry}, types
    called = {n for n in safe_shapely.GEOMETRY_ATTRIBUTES if re.search(rf"\.{n}\b", WARM_UP)}
    assert called == set(safe_shapely.GEOMETRY_ATTRIBUTES)
    assert all(f"{name}(" in WARM_UP for name in (*safe_shapely.CONSTRUCTORS,
                                                   *safe_shapely.FUNCTIONS))


def test_caps_line_code_runs_as_in_its_examples() -> None:
    namespace = run(
        "line = LineString([[0, 0], [0.3, 0]])\n"
        "vertical = rotate(line, 90)\n"
        "pt = vertical.interpolate(0.5, normalized=True)\n"
        "mid = np.array(pt.coords[0])\n"
        "longer = scale(line, xfact=2, yfact=2)\n"
        "moved = translate(line, 0.1, -0.2)\n"
        "ok = isinstance(line, LineString) and not isinstance(line, Polygon)\n")
    assert np.allclose(namespace["mid"], [0.15, 0.0])
    assert namespace["longer"].length == pytest.approx(0.6)
    assert namespace["moved"].bounds == pytest.approx((0.1, -0.2, 0.4, -0.2))
    assert namespace["ok"] is True


def test_raw_shapely_hands_out_an_address_the_facade_does_not() -> None:
    raw = shapely.geometry.LineString([[0, 0], [1, 1]])
    address, length = raw.xy[0].buffer_info()  # an array.array: where its memory is
    assert address > 0 and length == 2
    assert isinstance(raw.wkb, bytes)
    assert "no attribute 'buffer_info'" in failure(
        "a = LineString([[0, 0], [1, 1]]).xy[0].buffer_info()\n")
    assert "LineString.wkb is not available" in failure("b = LineString([[0, 0], [1, 1]]).wkb\n")


def test_arguments_must_be_plain_data_or_geometries() -> None:
    raw = shapely.geometry.LineString(iter([(0, 0), (1, 1)]))  # raw shapely takes anything
    assert raw.length > 0
    assert "a list_iterator is not accepted" in failure(
        "line = LineString(iter([(0, 0), (1, 1)]))\n")
    assert "a function is not accepted" in failure(
        "def f():\n    return 1\np = Point(f)\n")


@pytest.mark.parametrize(("code", "message"), [
    ("g = LineString([[0, 0], [1, 1]])._geom\n", "rejected"),
    ("g = LineString([[0, 0], [1, 1]]).__class__\n", "rejected"),
    ("g = Point(1, 2).svg()\n", "Point.svg is not available"),
    ("m = mapping(Point(1, 2))\n", "`mapping` (shapely.geometry.mapping) is not offered"),
    ("m = shape.area\n", "`shape` (shapely.geometry.shape) is not offered"),
    ("import shapely\n", "shapely's geometry and affinity names"),
])
def test_what_is_not_offered_is_refused_with_its_name(code: str, message: str) -> None:
    assert message in failure(code)


def test_the_names_are_exactly_caps_two_star_imports() -> None:
    expected = set(shapely.geometry.__all__) | set(shapely.affinity.__all__)
    assert set(SHAPELY_NAMES) == expected


def test_code_may_rebind_a_shapely_name() -> None:
    assert run("box = 3\nscale = box * 2\n")["scale"] == 6


def test_fgen_leaves_provided_names_alone_and_writes_the_rest() -> None:
    code = ("line = LineString([start, end])\nv = rotate(line, 90)\n"
            "pts = interpolate_pts_on_line(line=v, n=3)\nstack_objects_in_order(object_names=n)\n")
    assert undefined_calls(code, lambda name: False) == [
        ("interpolate_pts_on_line", "pts = interpolate_pts_on_line(line=v, n=3)"),
        ("stack_objects_in_order", "stack_objects_in_order(object_names=n)")]


def test_the_facade_works_in_a_confined_code_process() -> None:
    """Everything shapely loads lazily was loaded by the zygote's warm-up: after
    confinement a code process cannot open a file."""
    process = CodeProcess({}, budget_s=10.0)
    try:
        result = process.run(WARM_UP + "out = [len(text), np.array(pt.coords[0]).tolist()]\n",
                             names=[], returns=["out"])
        leaked = process.run("ret_val = LineString([[0, 0], [1, 0]])\n", names=[],
                             returns=["ret_val"])
    finally:
        process.close()
    assert result.status == "completed", result.error
    assert result.values["out"][1] == [0.5, 0.0]
    assert leaked.status == "code_error" and "not plain data" in (leaked.error or "")


def test_a_geometry_bomb_in_c_is_ended_at_the_budget() -> None:
    """GEOS cannot be interrupted by the friendly timer: the code process's memory cap or
    the worker's kill at the budget ends it, whichever comes first, as the policy's fault."""
    from capbench.core.errors import CodeProcessFailure

    process = CodeProcess({}, budget_s=2.0)
    try:
        try:
            result = process.run("p = LineString([[0, 0], [1, 0]]).segmentize(1e-9)\n",
                                 names=[])
        except CodeProcessFailure as failure:
            assert "2 s code-time budget" in str(failure)
        else:
            assert result.status == "code_error" and "bad_alloc" in (result.error or "")
    finally:
        process.close()

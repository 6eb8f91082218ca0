"""The shapely that model-written code sees: CaP's geometry and affinity, behind a facade.

Code as Policies gave its code every name of `shapely.geometry` and `shapely.affinity`
(its `fixed_vars`: `from shapely.geometry import *`, `from shapely.affinity import *`), and
its parse_position and fgen examples build lines with `LineString(...)`,
`.interpolate(...)`, `rotate(...)` and `scale(...)`. Here those names are an allowlist:
the geometry constructors and `box`, and the five affine functions. What they return is
plain data (floats, bools, strings, tuples, numeric numpy arrays) or a `Geometry` facade,
which offers an allowlist of shapely's properties and methods and keeps the real geometry
where code cannot name it (a private slot, refused by the AST check). Nothing here hands
out a shapely module, a raw geometry, bytes (`wkb`), an `array.array` (whose
`buffer_info()` is an address) or anything of ctypes; arguments must be plain data or
facades, so shapely never calls back into model code.

CaP's `mapping` and `shape` (GeoJSON dictionaries) are not offered: they are bound to a
refusal that names them, so code that uses them learns why at once (and fgen does not try
to write them). As with numpy, the code process, not this facade, is the boundary
(docs/sandbox.md).
"""

from __future__ import annotations

import array
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, NoReturn

import numpy
import shapely
from shapely import affinity, geometry
from shapely.coords import CoordinateSequence
from shapely.geometry.base import BaseGeometry, GeometrySequence
from shapely.geometry.polygon import InteriorRingSequence

from capbench.isolation.check import SHAPELY_GLOBALS
from capbench.isolation.safe_numpy import NumpyFacade

CONSTRUCTORS: tuple[str, ...] = (
    "Point", "LineString", "LinearRing", "Polygon", "MultiPoint", "MultiLineString",
    "MultiPolygon", "GeometryCollection",
)
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "box": geometry.box, "affine_transform": affinity.affine_transform,
    "rotate": affinity.rotate, "scale": affinity.scale, "skew": affinity.skew,
    "translate": affinity.translate,
}
STYLES: tuple[str, ...] = ("CAP_STYLE", "JOIN_STYLE")
# Names of CaP's `import *` that the sandbox does not offer, and what each was.
REFUSED: dict[str, str] = {"mapping": "shapely.geometry.mapping",
                           "shape": "shapely.geometry.shape"}

# What a `Geometry` facade answers: properties (read as attributes) and methods.
_PROPERTY_NAMES = """
    area length bounds centroid convex_hull envelope boundary exterior interiors geoms
    coords xy x y z has_z is_empty is_valid is_simple is_ring is_closed is_ccw geom_type wkt
    minimum_rotated_rectangle oriented_envelope minimum_clearance
"""
_METHOD_NAMES = """
    interpolate project line_interpolate_point line_locate_point distance hausdorff_distance
    buffer simplify intersection union difference symmetric_difference contains
    contains_properly covers covered_by crosses disjoint equals equals_exact dwithin
    intersects overlaps touches within relate relate_pattern representative_point
    point_on_surface normalize reverse segmentize offset_curve
"""
PROPERTIES: frozenset[str] = frozenset(_PROPERTY_NAMES.split())
METHODS: frozenset[str] = frozenset(_METHOD_NAMES.split())
GEOMETRY_ATTRIBUTES: frozenset[str] = PROPERTIES | METHODS

_PLAIN = (bool, int, float, str, numpy.bool_, numpy.integer, numpy.floating)
_NUMERIC_KINDS = frozenset("biuf")


class Geometry:
    """A shapely geometry as model code holds it: allowlisted properties and methods only."""

    __slots__ = ("_geom",)

    def __init__(self, geom: BaseGeometry) -> None:
        object.__setattr__(self, "_geom", geom)

    def __getattr__(self, name: str) -> Any:
        geom = object.__getattribute__(self, "_geom")
        if name in PROPERTIES:
            return wrap(getattr(geom, name))
        if name in METHODS:
            return _facade_function(f"{geom.geom_type}.{name}", getattr(geom, name))
        raise AttributeError(
            f"{geom.geom_type}.{name} is not available in the sandbox (a geometry offers its "
            "coordinates and measures, e.g. coords, xy, length, area, bounds, centroid, and "
            "geometric methods, e.g. interpolate, project, distance, buffer, intersection)")

    def __setattr__(self, name: str, value: object) -> NoReturn:
        raise AttributeError("geometries are read-only in the sandbox")

    def __delattr__(self, name: str) -> NoReturn:
        raise AttributeError("geometries are read-only in the sandbox")

    def __dir__(self) -> list[str]:
        return sorted(GEOMETRY_ATTRIBUTES)

    def __repr__(self) -> str:
        return f"<{object.__getattribute__(self, '_geom').wkt}>"

    def __str__(self) -> str:
        return str(object.__getattribute__(self, "_geom").wkt)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Geometry) and bool(_raw(self) == _raw(other))

    def __hash__(self) -> int:
        return hash(_raw(self))

    def __bool__(self) -> bool:
        return not _raw(self).is_empty

    def __or__(self, other: Geometry) -> Geometry:
        return wrap(_raw(self) | _raw(other))

    def __and__(self, other: Geometry) -> Geometry:
        return wrap(_raw(self) & _raw(other))

    def __sub__(self, other: Geometry) -> Geometry:
        return wrap(_raw(self) - _raw(other))

    def __xor__(self, other: Geometry) -> Geometry:
        return wrap(_raw(self) ^ _raw(other))


def _raw(value: object) -> BaseGeometry:
    if not isinstance(value, Geometry):
        raise TypeError(f"expected a geometry, got {type(value).__name__}")
    return object.__getattribute__(value, "_geom")


def wrap(value: object) -> Any:
    """A shapely result as model code may hold it: plain data or `Geometry` facades."""
    if value is None or isinstance(value, _PLAIN):
        return value
    if isinstance(value, BaseGeometry):
        return Geometry(value)
    if isinstance(value, CoordinateSequence):
        return tuple(tuple(float(c) for c in point) for point in value)
    if isinstance(value, (GeometrySequence, InteriorRingSequence)):
        return tuple(wrap(part) for part in value)
    if isinstance(value, array.array):
        return numpy.array(value.tolist(), dtype=float)
    if isinstance(value, numpy.ndarray):
        if value.dtype.kind in _NUMERIC_KINDS:
            return value
        return tuple(wrap(part) for part in value.tolist())
    if isinstance(value, (tuple, list)):
        return type(value)(wrap(part) for part in value)
    raise TypeError(f"shapely returned a {type(value).__name__}, which the sandbox does "
                    "not hand to model code")


def unwrap(value: object) -> Any:
    """A model-code argument as shapely takes it; anything but plain data or facades is
    refused, so shapely never calls back into model code."""
    if value is None or isinstance(value, _PLAIN):
        return value
    if isinstance(value, Geometry):
        return _raw(value)
    if isinstance(value, numpy.ndarray):
        if value.dtype.kind in _NUMERIC_KINDS:
            return value
        return [unwrap(part) for part in value.tolist()]
    if isinstance(value, (tuple, list)):
        return type(value)(unwrap(part) for part in value)
    raise TypeError(f"a {type(value).__name__} is not accepted by shapely in the sandbox "
                    "(pass numbers, lists or arrays of numbers, or geometries)")


def _facade_function(path: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def call(*args: Any, **kwargs: Any) -> Any:
        return wrap(fn(*unwrap(args), **{k: unwrap(v) for k, v in kwargs.items()}))

    call.__name__ = call.__qualname__ = path.rsplit(".", 1)[-1]
    return call


class _Constructor(type):
    """A geometry type for model code: calling it builds a facade, `isinstance` checks one."""

    _real: type[BaseGeometry]

    def __instancecheck__(cls, obj: object) -> bool:
        return isinstance(obj, Geometry) and isinstance(_raw(obj), cls._real)

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        return wrap(cls._real(*unwrap(args), **{k: unwrap(v) for k, v in kwargs.items()}))

    def __repr__(cls) -> str:
        return f"<sandboxed shapely.geometry.{cls.__name__}>"


def _constructor(name: str) -> type:
    return _Constructor(name, (), {"_real": getattr(geometry, name), "__slots__": ()})


class ReadOnlyNamespace(NumpyFacade):
    """Named constants (`CAP_STYLE.round`), read-only like the numpy facade."""

    __slots__ = ()

    def __getattr__(self, name: str) -> object:
        try:
            return self._members[name]
        except KeyError:
            raise AttributeError(f"{self._path} has no {name!r}") from None

    def __repr__(self) -> str:
        return f"<sandboxed {self._path}>"


class Refused:
    """A name CaP's code could use that the sandbox does not offer: using it says so."""

    __slots__ = ("_name", "_origin")

    def __init__(self, name: str, origin: str) -> None:
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_origin", origin)

    def _refuse(self) -> NoReturn:
        name, origin = (object.__getattribute__(self, "_name"),
                        object.__getattribute__(self, "_origin"))
        raise NameError(f"`{name}` ({origin}) is not offered in capbench's sandbox; of "
                        f"shapely it offers {', '.join(OFFERED)}")

    def __call__(self, *args: object, **kwargs: object) -> NoReturn:
        self._refuse()

    def __getattr__(self, name: str) -> NoReturn:
        self._refuse()

    def __repr__(self) -> str:
        return f"<not offered: {object.__getattribute__(self, '_origin')}>"


def _styles(name: str) -> ReadOnlyNamespace:
    cls = getattr(geometry, name)
    return ReadOnlyNamespace(name, {k: v for k, v in vars(cls).items()
                                    if not k.startswith("_") and isinstance(v, int)})


OFFERED: tuple[str, ...] = (*CONSTRUCTORS, *FUNCTIONS, *STYLES)


def build_names() -> dict[str, object]:
    """Every shapely name model code sees, offered or refused (CaP's two `import *`)."""
    names: dict[str, object] = {name: _constructor(name) for name in CONSTRUCTORS}
    names.update({name: _facade_function(f"shapely.affinity.{name}", fn)
                  for name, fn in FUNCTIONS.items()})
    names.update({name: _styles(name) for name in STYLES})
    names.update({name: Refused(name, origin) for name, origin in REFUSED.items()})
    return names


SHAPELY_NAMES: Mapping[str, object] = MappingProxyType(build_names())
if set(SHAPELY_NAMES) != set(geometry.__all__) | set(affinity.__all__) or (
        set(SHAPELY_NAMES) != SHAPELY_GLOBALS):
    raise RuntimeError(f"shapely {shapely.__version__}'s geometry and affinity names differ from "
                       "the facade's: offer or refuse each in capbench/isolation/safe_shapely.py "
                       "and list it in check.SHAPELY_GLOBALS")
SHAPELY_VERSION: str = shapely.__version__

# Run once in the zygote (after numpy's warm-up), so that whatever shapely loads lazily is
# loaded before a code process loses the right to open files; it touches every
# constructor, function, property and method offered.
WARM_UP = """
line = LineString([[0.0, 0.0], [1.0, 0.0]])
square = Polygon([(0, 0), (1, 0), (1, 1), (0, 1)], [[(0.2, 0.2), (0.4, 0.2), (0.4, 0.4)]])
shapes = [Point(0.5, 0.5), Point([1, 2]), line, LinearRing([(0, 0), (1, 0), (1, 1)]), square,
          MultiPoint([(0, 0), (1, 1)]), MultiLineString([[(0, 0), (1, 1)], [(1, 0), (0, 1)]]),
          MultiPolygon([square]), GeometryCollection([line, Point(3, 3)]), box(0, 0, 1, 1)]
moved = [rotate(line, 90), rotate(line, 1.0, origin=Point(0, 0), use_radians=True),
         scale(line, xfact=2, yfact=2), skew(line, 10), translate(line, 0.1, 0.2),
         affine_transform(line, [1, 0, 0, 1, 0.5, 0.5]), line | square, line & square,
         square - line, square ^ line]
pt = line.interpolate(0.5, normalized=True)
seen = [np.array(pt.coords[0]), line.xy, pt.x, pt.y, Point(1, 2, 3).z, line.project(pt),
        line.length, square.area, square.bounds, square.centroid, square.exterior, square.interiors,
        square.convex_hull, square.envelope, square.boundary, square.minimum_rotated_rectangle,
        square.oriented_envelope, square.minimum_clearance, square.geom_type, square.wkt,
        square.is_valid, square.is_empty, square.is_simple, line.is_ring, line.is_closed,
        LinearRing([(0, 0), (1, 0), (1, 1)]).is_ccw, pt.has_z, shapes[5].geoms,
        line.line_interpolate_point(0.3), line.line_locate_point(pt), line.distance(pt),
        line.hausdorff_distance(square), square.buffer(0.1),
        square.buffer(0.1, cap_style=CAP_STYLE.square, join_style=JOIN_STYLE.mitre),
        line.buffer(0.1, cap_style="flat"),
        line.simplify(0.01), line.intersection(square), line.union(square),
        square.difference(line), square.symmetric_difference(line), square.contains(pt),
        square.contains_properly(pt), square.covers(pt), pt.covered_by(square),
        line.crosses(square), line.disjoint(square), line.equals(line),
        line.equals_exact(line, 1e-9), line.dwithin(pt, 0.1), line.intersects(square),
        line.overlaps(square), line.touches(square), pt.within(square), line.relate(square),
        line.relate_pattern(square, "*********"), square.representative_point(),
        square.point_on_surface(), square.normalize(), line.reverse(), line.segmentize(0.25),
        line.offset_curve(0.1), line == line]
text = [repr(v) for v in shapes + moved + seen] + [str(v) for v in shapes]
"""

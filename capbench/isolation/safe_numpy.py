"""The `np` that model-written code sees: numpy's numeric functions and types, nothing else.

An allowlist, not a denylist: numpy grows new ways to reach files (`np.load`, `np.save`,
`np.fromfile`, `np.memmap`, `np.lib.npyio`, `np.DataSource`), raw memory (`np.ctypeslib`,
`np.frombuffer`, `np.lib.stride_tricks.as_strided`) or global state (`np.random.seed`,
`np.set_printoptions`, `np.seterr`) with every release, and a name that is not listed here
simply does not exist for the code. The facade is read-only. `np.random` is left out on
purpose: randomness in the policy would make paired episodes unrepeatable, and no task
needs it.

Memory-unsafe entry points are absent even though the code process, not this facade, is
the boundary: `np.ndarray` and `np.dtype` are type checks only (`isinstance(a, np.ndarray)`
works, calling them does not: `np.ndarray(shape, dtype, buffer=, offset=)` reads and writes
raw memory), and the creation functions refuse object and raw (void) dtypes.

The arrays and scalars numpy hands back are real ones, so their methods are an allowlist
too (`ARRAY_ATTRIBUTES`, `DTYPE_ATTRIBUTES`): every other public name numpy's arrays,
scalars and dtypes have (`REFUSED_ARRAY_ATTRIBUTES`, computed from the installed numpy,
so a method a new release adds is refused until it is listed) is one the sandbox's AST
check refuses on any object. What is left out frees, reallocates, aliases or exposes an
array's memory: `a.resize(..., refcheck=False)` frees the buffer a live view still reads
and writes, `view` reinterprets it, `setflags`/`flags` make read-only memory writable,
`base`, `data`, `ctypes`, `strides`, `tobytes` (an object array's pointers), `getfield`/
`setfield`, `byteswap`, `dump`/`tofile`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping
from types import MappingProxyType
from typing import Any

import numpy

# Attribute names that reach files, ctypes or raw memory, on numpy itself or on its
# arrays and scalars (`a.tofile(path)`, `a.dump(path)`, `a.ctypes.data`). The sandbox's
# AST check refuses them on any object, so code learns at once why it was refused.
IO_AND_MEMORY_NAMES: frozenset[str] = frozenset({
    "load", "save", "savez", "savez_compressed", "savetxt", "loadtxt", "genfromtxt",
    "fromfile", "tofile", "fromregex", "frombuffer", "fromstring", "from_dlpack", "memmap",
    "dump", "dumps", "ctypes", "ctypeslib", "cffi", "data", "DataSource", "lib",
    "distutils", "f2py", "testing",
})

_CONSTANTS = "pi e inf nan newaxis euler_gamma"
_TYPE_CHECKS = ("ndarray", "dtype")
_TYPES = """
    generic number integer signedinteger unsignedinteger floating
    complexfloating bool bool_ int8 int16 int32 int64 uint8 uint16 uint32 uint64 intp uintp
    float16 float32 float64 complex64 complex128 int_ uint double single longdouble str_
    iinfo finfo
"""
_CREATION = """
    array asarray asanyarray ascontiguousarray copy zeros ones empty full zeros_like
    ones_like empty_like full_like arange linspace logspace geomspace eye identity diag
    diagflat diagonal tri tril triu meshgrid mgrid ogrid indices fromiter fromfunction
"""
_SHAPING = """
    reshape ravel transpose swapaxes moveaxis squeeze expand_dims concatenate concat stack
    vstack hstack dstack column_stack block split array_split hsplit vsplit tile repeat flip
    fliplr flipud roll rot90 append insert delete unique sort argsort lexsort argmax argmin
    nanargmax nanargmin argwhere nonzero flatnonzero where searchsorted clip take
    take_along_axis put_along_axis put place putmask copyto broadcast_to broadcast_arrays
    broadcast_shapes atleast_1d atleast_2d atleast_3d pad trim_zeros extract select
    choose compress partition argpartition count_nonzero isin intersect1d union1d setdiff1d
    setxor1d unravel_index ravel_multi_index ndenumerate ndindex
"""
_ELEMENTWISE = """
    abs absolute add subtract multiply divide true_divide floor_divide power float_power mod
    remainder fmod divmod negative positive sqrt square cbrt exp exp2 expm1 log log2 log10
    log1p logaddexp sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh
    arctanh hypot degrees radians deg2rad rad2deg floor ceil trunc rint round around fix sign
    signbit copysign heaviside maximum minimum fmax fmin reciprocal fabs modf frexp ldexp gcd
    lcm sinc unwrap isnan isinf isfinite isclose allclose array_equal array_equiv equal
    not_equal less less_equal greater greater_equal logical_and logical_or logical_not
    logical_xor isscalar ndim shape size
"""
_REDUCTIONS_AND_ALGEBRA = """
    sum prod cumsum cumprod mean median average std var min max amin amax ptp percentile
    quantile nansum nanprod nanmean nanmedian nanstd nanvar nanmin nanmax nanpercentile
    nanquantile nancumsum all any dot vdot inner outer matmul cross tensordot einsum kron
    trace diff ediff1d gradient interp convolve correlate histogram histogram2d bincount
    digitize nan_to_num real imag conj conjugate angle cov corrcoef polyfit polyval roots
    vectorize apply_along_axis piecewise result_type promote_types can_cast issubdtype
    array2string array_repr array_str format_float_positional format_float_scientific
"""
_LINALG = """
    norm vector_norm matrix_norm inv pinv det slogdet solve lstsq eig eigh eigvals eigvalsh
    svd svdvals qr cholesky matrix_rank matrix_power multi_dot cond LinAlgError
"""

# What code may read on an array or a numpy scalar, and on a dtype.
_ARRAY = """
    T mT all any argmax argmin argpartition argsort astype choose clip compress conj
    conjugate copy cumprod cumsum diagonal dot dtype fill flatten imag item itemsize max
    mean min nbytes ndim nonzero partition prod ptp put ravel real repeat reshape round
    searchsorted shape size sort squeeze std sum swapaxes take tolist trace transpose var
"""
_DTYPE = """
    alignment byteorder char descr fields hasobject isalignedstruct isbuiltin isnative
    itemsize kind metadata name names ndim num shape str subdtype
"""
ARRAY_ATTRIBUTES: frozenset[str] = frozenset(_ARRAY.split())
DTYPE_ATTRIBUTES: frozenset[str] = frozenset(_DTYPE.split())


def _public(*types: type) -> set[str]:
    return {name for t in types for name in dir(t) if not name.startswith("_")}


REFUSED_ARRAY_ATTRIBUTES: frozenset[str] = frozenset(
    _public(numpy.ndarray, numpy.generic, numpy.dtype) - ARRAY_ATTRIBUTES - DTYPE_ATTRIBUTES
)

TOP_LEVEL_NAMES: tuple[str, ...] = _TYPE_CHECKS + tuple(
    " ".join((_CONSTANTS, _TYPES, _CREATION, _SHAPING, _ELEMENTWISE,
              _REDUCTIONS_AND_ALGEBRA)).split()
)
# Object arrays plus raw buffers turn integers into pointers; void dtypes hide fields.
_UNSAFE_DTYPE_KINDS = frozenset("OV")
LINALG_NAMES: tuple[str, ...] = tuple(_LINALG.split())


class NumpyFacade:
    """A read-only namespace holding a fixed set of numpy members (`np`, `np.linalg`)."""

    __slots__ = ("_members", "_path")

    def __init__(self, path: str, members: Mapping[str, object]) -> None:
        object.__setattr__(self, "_path", path)
        object.__setattr__(self, "_members", MappingProxyType(dict(members)))

    def __getattr__(self, name: str) -> object:
        try:
            return self._members[name]
        except KeyError:
            raise AttributeError(
                f"{self._path}.{name} is not available in the sandbox (it offers numeric "
                "functions and types only: no files, raw memory, randomness or global settings)"
            ) from None

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{self._path} is read-only in the sandbox")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{self._path} is read-only in the sandbox")

    def __dir__(self) -> list[str]:
        return sorted(self._members)

    def __repr__(self) -> str:
        return f"<sandboxed {self._path}: {len(self._members)} numeric names>"


class _TypeCheckOnly(type):
    """A stand-in for a numpy type that `isinstance` accepts and nothing can call."""

    _real: type

    def __instancecheck__(cls, obj: object) -> bool:
        return isinstance(obj, cls._real)

    def __call__(cls, *args: object, **kwargs: object) -> Any:
        raise TypeError(f"np.{cls.__name__}(...) is not available in the sandbox; use "
                        "np.array, np.zeros, np.float64 and friends")


def _type_check(name: str) -> type:
    return _TypeCheckOnly(name, (), {"_real": getattr(numpy, name), "__slots__": ()})


def _refusing_unsafe_dtypes(fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def checked(*args: Any, **kwargs: Any) -> Any:
        for value in (kwargs.get("dtype"), *args[1:]):
            if isinstance(value, (str, type, numpy.dtype)) and _unsafe_dtype(value):
                raise TypeError(f"np.{fn.__name__}: object and void dtypes are not "
                                "available in the sandbox")
        return fn(*args, **kwargs)
    return checked


def _unsafe_dtype(value: object) -> bool:
    try:
        return numpy.dtype(value).kind in _UNSAFE_DTYPE_KINDS  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return False


def _pick(module: object, names: Iterable[str]) -> dict[str, object]:
    """The listed members that this numpy version has (a few names come and go)."""
    return {name: getattr(module, name) for name in names if hasattr(module, name)}


def build_facade() -> NumpyFacade:
    """The `np` facade over the installed numpy."""
    members = _pick(numpy, TOP_LEVEL_NAMES)
    members.update({name: _type_check(name) for name in _TYPE_CHECKS})
    for name in _CREATION.split():
        if name in members:
            members[name] = _refusing_unsafe_dtypes(members[name])  # type: ignore[arg-type]
    members["linalg"] = NumpyFacade("np.linalg", _pick(numpy.linalg, LINALG_NAMES))
    return NumpyFacade("np", members)


SAFE_NP: NumpyFacade = build_facade()

"""Plain data between a worker and its code process: tagged JSON, size-capped frames.

Nothing that crosses is ever unpickled: a message is a JSON object, and values inside it
are JSON with a few tags (`$t` tuple, `$d` dict as pairs, `$f` a non-finite float, `$a` a
numeric numpy array as dtype, shape and a flat list). `decode` accepts only those
shapes, so what the code process sends can at worst be wrong data, never an object. A
frame is a 4-byte big-endian length and the UTF-8 JSON; a frame above `MAX_FRAME_BYTES`
is refused before it is read.
"""

from __future__ import annotations

import json
import math
import socket
import struct
from typing import Any

import numpy as np

MAX_FRAME_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 32
MAX_ITEMS = 1_000_000
_HEADER = struct.Struct(">I")
_ARRAY_KINDS = frozenset("biuf")
_FLOAT_TAGS = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


class WireError(ValueError):
    """Raised when a value is not plain data, or a frame breaks the protocol."""


class ChannelClosed(EOFError):
    """Raised when the other end has gone (closed its socket or died)."""


def encode(value: Any) -> Any:
    """`value` as JSON-ready data; raises `WireError` for anything but plain data."""
    return _Encoder().visit(value, 0)


class _Encoder:
    def __init__(self) -> None:
        self.items = 0
        self.chars = 0

    def visit(self, value: Any, depth: int) -> Any:
        self.items += 1
        if depth > MAX_DEPTH or self.items > MAX_ITEMS:
            raise WireError("the value is nested too deeply or holds too many items")
        if isinstance(value, str):
            self.chars += len(value)
            if self.chars > MAX_FRAME_BYTES:
                raise WireError(f"the value holds more than {MAX_FRAME_BYTES:,} characters of "
                                "text (the limit of one message)")
            return value
        if value is None or isinstance(value, bool):
            return value
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float):
            return float(value) if math.isfinite(value) else {"$f": repr(float(value))}
        if isinstance(value, np.ndarray):
            return self.array(value)
        if isinstance(value, np.generic):
            return self.visit(value.item(), depth)
        if isinstance(value, list):
            return [self.visit(v, depth + 1) for v in value]
        if isinstance(value, tuple):
            return {"$t": [self.visit(v, depth + 1) for v in value]}
        if isinstance(value, dict):
            return {"$d": [[self.visit(k, depth + 1), self.visit(v, depth + 1)]
                           for k, v in value.items()]}
        raise WireError(f"a {type(value).__name__} is not plain data (use numbers, strings, "
                        "lists, tuples, dicts and numeric arrays)")

    def array(self, value: np.ndarray) -> Any:
        if value.dtype.kind not in _ARRAY_KINDS:
            raise WireError(f"arrays of dtype {value.dtype} cannot be passed (numeric only)")
        self.items += value.size
        if self.items > MAX_ITEMS:
            raise WireError("the array is too large to pass")
        flat = [self.visit(v, 0) for v in value.ravel().tolist()] if value.dtype.kind == "f" \
            else value.ravel().tolist()
        return {"$a": [value.dtype.str, list(value.shape), flat]}


def decode(data: Any, depth: int = 0) -> Any:
    """The value `encode` produced; raises `WireError` for any other shape."""
    if depth > MAX_DEPTH:
        raise WireError("the value is nested too deeply")
    if data is None or isinstance(data, (bool, int, float, str)):
        return data
    if isinstance(data, list):
        return [decode(v, depth + 1) for v in data]
    if isinstance(data, dict) and len(data) == 1:
        (tag, body), = data.items()
        if tag == "$t" and isinstance(body, list):
            return tuple(decode(v, depth + 1) for v in body)
        if tag == "$d" and isinstance(body, list):
            return _decode_dict(body, depth)
        if tag == "$f" and body in _FLOAT_TAGS:
            return _FLOAT_TAGS[body]
        if tag == "$a" and isinstance(body, list) and len(body) == 3:
            return _decode_array(*body)
    raise WireError(f"not a plain-data encoding: {str(data)[:80]}")


def _decode_dict(pairs: list[Any], depth: int) -> dict[Any, Any]:
    out: dict[Any, Any] = {}
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2):
            raise WireError("a dict is encoded as [key, value] pairs")
        key = decode(pair[0], depth + 1)
        try:
            out[key] = decode(pair[1], depth + 1)
        except TypeError:
            raise WireError(f"a dict key must be hashable, not {type(key).__name__}") from None
    return out


def _decode_array(dtype: Any, shape: Any, flat: Any) -> np.ndarray:
    if not (isinstance(dtype, str) and isinstance(shape, list) and isinstance(flat, list)):
        raise WireError("an array is encoded as [dtype, shape, values]")
    try:
        kind = np.dtype(dtype)
    except TypeError:
        raise WireError(f"unknown dtype {dtype!r}") from None
    if kind.kind not in _ARRAY_KINDS or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise WireError(f"arrays of dtype {dtype!r} and shape {shape!r} cannot be passed")
    if math.prod(shape) != len(flat) or len(flat) > MAX_ITEMS:
        raise WireError("the array's shape does not match its values")
    values = [decode(v, 1) for v in flat] if kind.kind == "f" else flat
    if not all(isinstance(v, (bool, int, float)) for v in values):
        raise WireError("an array holds numbers only")
    try:
        return np.array(values, dtype=kind).reshape(shape)
    except (OverflowError, ValueError):
        raise WireError(f"the values do not fit dtype {dtype!r}") from None


def send(sock: socket.socket, message: dict[str, Any]) -> None:
    """Write one frame; a message above the cap raises `WireError` before anything is sent."""
    body = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
    if len(body) > MAX_FRAME_BYTES:
        raise WireError(f"a message of {len(body):,} bytes is above the "
                        f"{MAX_FRAME_BYTES:,}-byte limit")
    try:
        sock.sendall(_HEADER.pack(len(body)) + body)
    except (BrokenPipeError, ConnectionResetError) as exc:
        raise ChannelClosed(str(exc)) from None


def receive(sock: socket.socket) -> dict[str, Any]:
    """Read one frame; raises `ChannelClosed` at EOF and `WireError` for a bad frame.

    A socket timeout (`socket.timeout`) passes through to the caller.
    """
    (length,) = _HEADER.unpack(_read_exactly(sock, _HEADER.size))
    if length > MAX_FRAME_BYTES:
        raise WireError(f"a message of {length:,} bytes is above the "
                        f"{MAX_FRAME_BYTES:,}-byte limit")
    try:
        message = json.loads(_read_exactly(sock, length))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise WireError(f"a message is not JSON: {exc}") from None
    if not isinstance(message, dict):
        raise WireError("a message must be a JSON object")
    return message


def _read_exactly(sock: socket.socket, n: int) -> bytes:
    chunks, left = [], n
    while left:
        try:
            chunk = sock.recv(min(left, 1 << 20))
        except ConnectionResetError:
            chunk = b""
        if not chunk:
            raise ChannelClosed("the other end closed the channel")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)

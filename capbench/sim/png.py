"""PNG encoding of rendered RGB images with zlib and struct alone (no imaging library).

The image a model is shown (`observation: image`) is hashed into the cassette key, so its
bytes must be the same in every process and on every machine that renders the same
pixels: this encoder writes one fixed layout (8-bit RGB, no interlace, filter 0 on every
row, zlib level 6, no ancillary chunks), whatever imaging library is installed.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_LEVEL = 6


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode_png(rgb: np.ndarray) -> bytes:
    """`rgb` (height x width x 3, uint8) as PNG bytes."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected a height x width x 3 uint8 image, got {rgb.dtype} "
                         f"{rgb.shape}")
    height, width, _ = rgb.shape
    rows = np.zeros((height, width * 3 + 1), dtype=np.uint8)  # a 0 (no filter) byte per row
    rows[:, 1:] = rgb.reshape(height, width * 3)
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB
    return (SIGNATURE + _chunk(b"IHDR", header)
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), _LEVEL)) + _chunk(b"IEND", b""))


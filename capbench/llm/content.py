"""Content parts of chat messages: text, and images as PNG data URLs (OpenAI's format).

A message's `content` is a string or a list of parts, `{"type": "text", "text": ...}` and
`{"type": "image_url", "image_url": {"url": "data:image/png;base64,..."}}`, which litellm
and OpenAI-compatible servers both take. An image's bytes go to the provider and nowhere
else: cassettes, records and traces keep its digest instead (`without_image_bytes`: the
sha256 of the bytes and their size), and token estimates count an image by its size in
pixels (`image_tokens`), not by the length of its base64 text.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import math
import struct
from collections.abc import Callable
from typing import Any

IMAGE_PART = "image_url"
PNG_DATA_URL = "data:image/png;base64,"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# OpenAI's high-detail image tokens (the formula litellm's token_counter applies too): the
# image is scaled to fit 2048 x 2048, then its shorter side to 768 if longer, and costs a
# base plus a price per 512-pixel tile (docs/observation.md).
_FIT, _SHORT_SIDE, _TILE = 2048, 768, 512
_BASE_TOKENS, _TILE_TOKENS = 85, 170


def text_part(text: str) -> dict[str, Any]:
    return {"type": "text", "text": text}


def image_part(png: bytes) -> dict[str, Any]:
    """A PNG as an image content part (a base64 data URL)."""
    return {"type": IMAGE_PART,
            "image_url": {"url": PNG_DATA_URL + base64.b64encode(png).decode("ascii")}}


def message_text(message: dict[str, Any]) -> str:
    """A message's text: its string content, or its text parts joined by newlines."""
    content = message.get("content")
    if isinstance(content, str):
        return content
    if isinstance(content, list):
        return "\n".join(str(part.get("text", "")) for part in content
                         if isinstance(part, dict) and part.get("type") == "text")
    return ""


def _data(part: Any) -> bytes | None:
    """The bytes of an image part's base64 data URL; None for any other value."""
    if not isinstance(part, dict) or part.get("type") != IMAGE_PART:
        return None
    image = part.get("image_url")
    url = image.get("url") if isinstance(image, dict) else image
    if not isinstance(url, str) or not url.startswith("data:") or ";base64," not in url:
        return None
    try:
        return base64.b64decode(url.split(";base64,", 1)[1], validate=True)
    except (binascii.Error, ValueError):
        return None


def _map_images(value: Any, replace: Callable[[dict[str, Any], bytes], Any]) -> Any:
    """`value` (messages, or anything holding them) with each data-URL image part
    replaced by `replace(part, its bytes)`; everything else as it is."""
    data = _data(value)
    if data is not None:
        return replace(value, data)
    if isinstance(value, dict):
        return {key: _map_images(item, replace) for key, item in value.items()}
    if isinstance(value, list):
        return [_map_images(item, replace) for item in value]
    return value


def images(value: Any) -> list[bytes]:
    """The bytes of every data-URL image in `value`, in order."""
    found: list[bytes] = []
    _map_images(value, lambda part, data: found.append(data))
    return found


def image_digest(data: bytes) -> dict[str, Any]:
    """What a record or cassette keeps of an image: its hash and size, never its bytes."""
    return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def without_image_bytes(value: Any) -> Any:
    """`value` with each data-URL image part's URL replaced by the image's digest: what
    cassettes key on and keep, and what records and traces show."""
    return _map_images(value, lambda part, data: {"type": IMAGE_PART,
                                                  "image_url": image_digest(data)})


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, or None when `data` is not a PNG."""
    if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def image_tokens(size: tuple[int, int] | None) -> int:
    """Prompt tokens of one image of `size` (width, height) by OpenAI's high-detail
    formula; an image of unknown size counts as a large square (765 tokens)."""
    width, height = size if size is not None else (_FIT, _FIT)
    scale = min(1.0, _FIT / max(width, height, 1))
    width, height = width * scale, height * scale
    scale = min(1.0, _SHORT_SIDE / max(min(width, height), 1))
    tiles = math.ceil(width * scale / _TILE) * math.ceil(height * scale / _TILE)
    return _BASE_TOKENS + _TILE_TOKENS * tiles


def prompt_image_tokens(value: Any) -> int:
    """Prompt tokens of every image in `value`."""
    return sum(image_tokens(png_size(data)) for data in images(value))

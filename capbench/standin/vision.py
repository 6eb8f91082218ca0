"""What the stand-in sees in a picture: the colours on the table, read pixel by pixel.

The stand-in is no vision model. Shown the top view alone (`observation: image`), it
names the scene's objects from the picture: each palette colour (`capbench.core.scene.COLORS`)
that covers enough of it is on the table, as a block or a bowl (it reads colours, not
shapes). A colour it cannot see, it does not name; a blank picture shows it nothing.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, UnidentifiedImageError

from capbench.core.scene import COLORS
from capbench.llm.base import LLMRequest
from capbench.llm.content import images

KINDS = ("block", "bowl")
# A colour is on the table when this share of the picture's pixels has it: a block's top
# face is about 0.3 % of a 512-pixel top view.
MIN_SHARE = 0.001
# How far (in 0-255 levels) a pixel may lie from a shade of a palette colour; the table's
# own colour lies 17 levels from the nearest shade of gray.
TOLERANCE = 8.0
# The shades a palette colour takes under the renderer's light (sides darker than tops).
SHADES = (0.4, 1.05)


def seen_colours(png: bytes) -> list[str]:
    """The palette colours the picture shows, in palette order ([] for no picture)."""
    try:
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int64)
    except (UnidentifiedImageError, OSError, ValueError):
        return []
    packed = (pixels[..., 0] << 16 | pixels[..., 1] << 8 | pixels[..., 2]).ravel()
    colours, counts = np.unique(packed, return_counts=True)  # a flat-shaded picture has few
    rgb = np.stack([colours >> 16, colours >> 8 & 255, colours & 255], axis=1).astype(float)
    palette = np.asarray(list(COLORS.values()), dtype=float)
    dots = rgb @ palette.T  # colours of the picture x colours of the palette
    norms = (palette ** 2).sum(axis=1)
    shade = dots / norms
    # squared distance from each colour of the picture to the nearest shade of each
    residual = (rgb ** 2).sum(axis=1, keepdims=True) - dots ** 2 / norms
    fits = (residual < TOLERANCE ** 2) & (shade >= SHADES[0]) & (shade <= SHADES[1])
    best = np.argmin(np.where(fits, residual, np.inf), axis=1)
    covered = np.bincount(best[fits.any(axis=1)], weights=counts[fits.any(axis=1)],
                          minlength=len(palette))
    return [name for name, share in zip(COLORS, covered / len(packed), strict=True)
            if share >= MIN_SHARE]

def pictured_names(request: LLMRequest) -> list[str]:
    """The object names the request's pictures could show: every kind of each colour seen."""
    colours = dict.fromkeys(c for png in images(request.messages) for c in seen_colours(png))
    return [f"{colour} {kind}" for colour in colours for kind in KINDS]

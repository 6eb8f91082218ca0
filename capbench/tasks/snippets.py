"""Building blocks of oracle programs: the lines CaP-style code writes again and again."""

from __future__ import annotations

from capbench.tasks.vocab import PLACE_NORMALIZED

BLOCK_NAMES = "block_names = [name for name in get_obj_names() if 'block' in name]"
BOWL_NAMES = "bowl_names = [name for name in get_obj_names() if 'bowl' in name]"


def place_pos(place: str, var: str = "place_pos") -> str:
    """`var = denormalize_xy([u, v])` for a named corner or side."""
    u, v = PLACE_NORMALIZED[place]
    return f"{var} = denormalize_xy([{u}, {v}])"


def lines(*code: str) -> str:
    """A program from its lines (each may hold several), newline-terminated."""
    return "\n".join(code) + "\n"

"""Building blocks of oracle programs: the lines CaP-style code writes again and again."""

from __future__ import annotations

from capbench.tasks.vocab import PLACE_NORMALIZED

BLOCK_NAMES = "block_names = [name for name in get_obj_names() if 'block' in name]"
# Stack each block on the previous one, by name: the API then places it on that block's
# top face, which is gentler and more precise than lowering onto a point.
STACK_ON_PREVIOUS = """for i in range(1, len(block_names)):
    put_first_on_second(block_names[i], block_names[i - 1])"""


def place_pos(place: str, var: str = "place_pos") -> str:
    """`var = denormalize_xy([u, v])` for a named corner or side."""
    u, v = PLACE_NORMALIZED[place]
    return f"{var} = denormalize_xy([{u}, {v}])"


def lines(*code: str) -> str:
    """A program from its lines (each may hold several), newline-terminated."""
    return "\n".join(code) + "\n"

"""A fake model that answers a CaP-format prompt folder the way CaP's Codex did.

The folder `cap_format/` holds six LMP prompts in Code as Policies' format (its LMP names,
no system file, shapely imports, `objects = [...]` and `# query` lines), all written for
these tests. `CapStyleModel` answers requests built from it: it knows which LMP asks by
the prompt the request starts with (there is no system message to say so), reads the
last `# query.` line, and writes the code CaP's examples would lead a model to, with
shapely lines (`LineString`, `.interpolate`, `rotate`, `translate`) and keyword-argument
call sites left for fgen (`make_line(start=..., end=...)`,
`stack_objects_in_order(object_names=...)`).
"""

from __future__ import annotations

import ast
import re
import threading
from pathlib import Path
from typing import Any

from tests.llm.fakes import Reply, chat_body  # noqa: E402

CAP_FORMAT_DIR = Path(__file__).parent / "cap_format"
LMPS = ("tabletop_ui", "parse_obj_name", "parse_position", "parse_question",
        "transform_shape_pts", "fgen")
_QUERY = re.compile(r"^# (.+?)\.?\s*$", re.MULTILINE)
_OBJECTS = re.compile(r"^objects = (\[.*\])\s*$", re.MULTILINE)
# The angles (degrees) a line of each kind may run at, as the line template accepts.
LINE_ANGLES = {"horizontal": (0,), "vertical": (90,), "diagonal": (45, -45)}

FGEN_BODIES = {
    "make_line": (
        "def make_line(start, end):\n"
        "    return LineString([np.array(start), np.array(end)])\n"),
    "interpolate_pts_on_line": (
        "def interpolate_pts_on_line(line, n):\n"
        "    ts = np.linspace(0, 1, n)\n"
        "    return np.array([line.interpolate(t, normalized=True).coords[0] for t in ts])\n"),
    "stack_objects_in_order": (
        "def stack_objects_in_order(object_names):\n"
        "    for lower, upper in zip(object_names[:-1], object_names[1:]):\n"
        "        put_first_on_second(upper, lower)\n"),
}


def line_position_code(kind: str, n: int) -> str:
    """parse_position's answer to 'a {kind} line with {n} points ...': candidate lines
    through the middle, rotated and shifted with shapely, the one whose points keep
    farthest from every object."""
    return (
        "middle_pos = denormalize_xy([0.5, 0.5])\n"
        f"half = ({n} - 1) * 0.1 / 2\n"
        "base_line = make_line(start=middle_pos + [-half, 0], end=middle_pos + [half, 0])\n"
        "obstacles = MultiPoint([get_obj_pos(name) for name in get_obj_names()])\n"
        "candidates = []\n"
        f"for angle in {list(LINE_ANGLES[kind])}:\n"
        "    line = rotate(base_line, angle)\n"
        "    normal = np.array([-np.sin(np.deg2rad(angle)), np.cos(np.deg2rad(angle))])\n"
        "    for offset in np.linspace(-0.2, 0.2, 9):\n"
        "        candidates.append(translate(line, *(offset * normal)))\n"
        "def clearance(line):\n"
        f"    pts = interpolate_pts_on_line(line=line, n={n})\n"
        "    return min(obstacles.distance(Point(pt)) for pt in pts)\n"
        "best_line = max(candidates, key=clearance)\n"
        f"ret_val = interpolate_pts_on_line(line=best_line, n={n})\n")


def defined(signature: str) -> str:
    node = ast.parse(signature).body[0]
    value = node.value if isinstance(node, (ast.Assign, ast.Expr)) else None
    assert isinstance(value, ast.Call) and isinstance(value.func, ast.Name), signature
    return value.func.id


class CapStyleModel:
    """The fake's answers, keyed by LMP and query; `asked` counts requests per LMP."""

    def __init__(self, overrides: dict[str, str] | None = None) -> None:
        self.prompts = {name: (CAP_FORMAT_DIR / "cap" / f"{name}.txt").read_text().rstrip("\n")
                        for name in LMPS}
        self.overrides = overrides or {}
        self.asked: dict[str, int] = {}
        self.systems: list[dict[str, Any]] = []
        self._lock = threading.Lock()

    def lmp(self, user: str) -> str:
        found = [name for name, text in self.prompts.items() if user.startswith(text)]
        assert found, f"not a cap_format prompt: {user[:200]!r}"
        return found[0]

    def answer(self, lmp: str, user: str) -> str:
        query = _QUERY.findall(user)[-1].strip()
        if lmp in self.overrides:
            return self.overrides[lmp]
        if lmp == "tabletop_ui":
            return self._program(query)
        if lmp == "parse_obj_name" and query == "the blocks":
            objects = ast.literal_eval(_OBJECTS.findall(user)[-1])
            return f"ret_val = {[o for o in objects if o.endswith('block')]!r}\n"
        line = re.fullmatch(r"a (\w+) line with (\d+) points 10cm apart, clear of the "
                            r"other objects", query)
        if lmp == "parse_position" and line:
            return line_position_code(line.group(1), int(line.group(2)))
        if lmp == "fgen":
            name = defined(query.removeprefix("define function: "))
            return FGEN_BODIES.get(name, f"def {name}(*args, **kwargs):\n"
                                         f"    raise NotImplementedError('{name}')\n")
        raise AssertionError(f"{lmp} was asked {query!r}")

    @staticmethod
    def _program(instruction: str) -> str:
        line = re.fullmatch(r"put all the blocks in a (\w+) line", instruction.lower())
        if line:
            return (
                "block_names = parse_obj_name('the blocks', f'objects = {get_obj_names()}')\n"
                f"line_pts = parse_position(f'a {line.group(1)} line with {{len(block_names)}} "
                "points 10cm apart, clear of the other objects')\n"
                f"say('Making a {line.group(1)} line of the blocks')\n"
                "for block_name, pt in zip(block_names, line_pts):\n"
                "  put_first_on_second(block_name, pt)\n")
        if instruction.lower() == "stack all the blocks":
            return ("block_names = parse_obj_name('the blocks', f'objects = {get_obj_names()}')\n"
                    "say('Stacking the blocks')\n"
                    "stack_objects_in_order(object_names=block_names)\n")
        raise AssertionError(f"no CaP-style program for {instruction!r}")

    def __call__(self, body: dict[str, Any]) -> Reply:
        messages = body["messages"]
        users = [m["content"] for m in messages if m["role"] == "user"]
        lmp = self.lmp(users[-1])
        with self._lock:
            self.asked[lmp] = self.asked.get(lmp, 0) + 1
            self.systems += [m for m in messages if m["role"] == "system"]
        return Reply(body=chat_body(self.answer(lmp, users[-1]), model=body["model"]))

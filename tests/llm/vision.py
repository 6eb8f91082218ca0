"""A fake vision model for `observation: image`: it checks the picture before it answers.

`VisionServer` wraps the fake OpenAI-compatible server (`tests.llm.fakes`). It knows the
run's episodes (sampled here as the runner samples them) and, for each chat completion,
finds the episode by its instruction, decodes the request's PNG and looks where the scene
has each object (its settled position projected with the top camera's own geometry): the
pixel there must be that object's colour, not another palette colour or the table. A
request whose picture passes is answered as the scripted stand-in would (which reads the
names from the same picture); one without a picture, or whose picture fails, gets a
program that only says so, and its episode fails.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image

from capbench.core.scene import COLORS, SceneSpec
from capbench.llm.content import images, message_text
from capbench.sim import TabletopEnv
from capbench.sim.camera import project, top_view_png
from capbench.standin.reading import last_query
from tests.llm.fakes import FakeOpenAI, Reply, answer_as_scripted_model, chat_body, fake_openai

# The height of the face the top camera sees: a block's top, a bowl's floor.
SEEN_Z = {"block": 0.04, "bowl": 0.006}
# A pixel matches a colour within this distance from a shade of it (0-255 levels).
TOLERANCE = 10.0
# Pixels the checked patch reaches on each side of an object's projected centre.
PATCH = 2
TABLE_RGB = (191, 176, 154)  # the rendered table, measured: not any object's colour


def colour_at(pixels: np.ndarray, column: float, row: float) -> str:
    """The palette colour (or "table", or "none") of the patch at (column, row)."""
    r, c = int(row), int(column)
    if not (0 <= r < pixels.shape[0] and 0 <= c < pixels.shape[1]):
        return "none"
    patch = pixels[max(r - PATCH, 0):r + PATCH + 1, max(c - PATCH, 0):c + PATCH + 1]
    rgb = np.median(patch.reshape(-1, 3), axis=0)
    candidates = {**COLORS, "table": TABLE_RGB}
    best, distance = "none", TOLERANCE
    for name, colour in candidates.items():
        reference = np.asarray(colour, dtype=float)
        shade = float(rgb @ reference / (reference @ reference))
        off = float(np.linalg.norm(rgb - shade * reference))
        if 0.4 <= shade <= 1.05 and off < distance:
            best, distance = name, off
    return best


def picture_problems(scene: SceneSpec, png: bytes) -> list[str]:
    """What the picture gets wrong about `scene`: each object whose colour is not where
    the scene has it ([] when the picture shows the scene)."""
    try:
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    except OSError as exc:
        return [f"not an image: {exc}"]
    height, width, _ = pixels.shape
    if height != width:
        return [f"a {width} x {height} picture, not the square top view"]
    problems = []
    for obj in scene.objects:
        column, row = project("top", width, np.array([[obj.x, obj.y, SEEN_Z[obj.kind]]]))[0]
        seen = colour_at(pixels, column, row)
        if seen != obj.color:
            problems.append(f"{obj.name} at pixel ({column:.0f}, {row:.0f}) looks {seen}")
    return problems


def rendered_scene(scene: SceneSpec, size: int) -> bytes:
    """The top view of `scene`, as `observation: image` renders it."""
    env = TabletopEnv()
    try:
        env.reset(scene)
        return top_view_png(env.client, size)
    finally:
        env.close()


def _last_text(message: dict[str, Any]) -> str:
    """The text of a message's last text part (the query, after the picture)."""
    content = message.get("content")
    if isinstance(content, list):
        texts = [p for p in content if isinstance(p, dict) and p.get("type") == "text"]
        return message_text({"content": texts[-1:]})
    return message_text(message)


def scenes_by_instruction(episodes: list[Any]) -> dict[str, list[SceneSpec]]:
    """Each instruction of `episodes` (without its final full stop) and its scenes."""
    found: dict[str, list[SceneSpec]] = {}
    for episode in episodes:
        found.setdefault(episode.instruction.rstrip("."), []).append(episode.scene)
    return found


@dataclass
class Checked:
    """One request the vision model saw: its instruction and what its picture got wrong."""

    instruction: str
    pictures: int
    problems: list[str]
    listed_objects: bool
    image_sizes: list[int] = field(default_factory=list)


class VisionServer:
    """The fake vision model over HTTP; `checked` holds one entry per episode call."""

    def __init__(self, scenes: dict[str, list[SceneSpec]]) -> None:
        """`scenes` maps each instruction of the run to the scenes it is asked in."""
        self.scenes = scenes
        self.checked: list[Checked] = []
        self._lock = threading.Lock()

    def respond(self, body: dict[str, Any]) -> Reply:
        if body.get("max_tokens") == 1:  # the run's preflight
            return Reply()
        users = [m for m in body["messages"] if m.get("role") == "user"]
        query = _last_text(users[0]) if users else ""
        instruction = (last_query(query) or query.strip()).rstrip(".")
        pictures = images(body["messages"])
        candidates = self.scenes.get(instruction, [])
        if not candidates:
            problems = [f"no episode of the run is worded {instruction!r}"]
        elif not pictures:
            problems = ["the request holds no picture"]
        else:  # the picture must show one of the scenes asked with this instruction
            found = [picture_problems(scene, pictures[0]) for scene in candidates]
            problems = min(found, key=len)
        with self._lock:
            self.checked.append(Checked(instruction, len(pictures), problems,
                                        "objects = [" in query, [len(p) for p in pictures]))
        if problems:
            program = f"say({'the picture is wrong: ' + '; '.join(problems)!r})"
            return Reply(body=chat_body(f"Reasoning:\nnone.\nCode:\n```python\n{program}\n```"))
        return answer_as_scripted_model(body)


@contextmanager
def vision_server(scenes: dict[str, list[SceneSpec]]) -> Iterator[tuple[VisionServer, FakeOpenAI]]:
    vision = VisionServer(scenes)
    with fake_openai(vision.respond) as server:
        yield vision, server

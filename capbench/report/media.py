"""Pictures and animations of the tabletop, for people: `render`, `show` and the HTML report.

A picture is the top view with a label beside each object and the places the
instruction names marked, next to the front view, which shows the arm (the top
camera's near plane clips it away). Scenes for pictures and the speed benchmark are
sampled here too, like the task suite's, and GIFs are written here.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from capbench.core.errors import SceneError
from capbench.core.scene import (
    BLOCK_SIZE,
    BOWL_DIAMETER,
    COLORS,
    CORNERS,
    MIDDLE,
    SIDES,
    SceneSpec,
    SceneState,
)

if TYPE_CHECKING:
    from PIL import Image, ImageDraw, ImageFont

    from capbench.results.record import EpisodeRecord
    from capbench.sim import TabletopEnv
    from capbench.sim.camera import Camera
    from capbench.sim.replay import Replay

    Font = ImageFont.FreeTypeFont | ImageFont.ImageFont

PLACES: dict[str, tuple[float, float]] = {**CORNERS, **SIDES, "middle": MIDDLE}
# How far a named place reaches when a checker judges "at the place" (docs/tasks.md).
PLACE_RADIUS_M = 0.08
_INK, _PAPER, _ACCENT = (20, 20, 20), (255, 255, 255), (214, 39, 40)


def load_scene(path: Path) -> tuple[SceneSpec, SceneState | None, str | None]:
    """A scene from JSON: a list of objects, {"objects": [...]}, or an episode record
    (its "scene", its "final_state" and its "instruction" when it has them); each object
    has name, kind, color, x, y."""
    from pydantic import ValidationError

    from capbench.results.record import ObjectRecord, PoseRecord

    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"cannot read scene file {path}: {exc}") from None
    record = data if isinstance(data, dict) else {}
    final = record.get("final_state")
    objects = record.get("objects", record.get("scene")) if record else data
    if not isinstance(objects, list):
        raise SceneError(f"{path}: expected a list of objects, or an object with 'objects'")
    try:
        scene = SceneSpec(objects=tuple(ObjectRecord.model_validate(o).to_spec() for o in objects))
        state = None if final is None else SceneState(
            objects=tuple(PoseRecord.model_validate(p).to_pose() for p in final))
    except ValidationError as exc:
        raise SceneError(f"{path}: bad object: {exc.errors()[0]['msg']}") from None
    instruction = record.get("instruction")
    return scene, state, instruction if isinstance(instruction, str) else None


def random_scene(seed: int, blocks: int, bowls: int) -> SceneSpec:
    """A scene like the task suite's: distinct colours, spawned apart, from `seed`."""
    from capbench.tasks.scenes import spawn

    if blocks + bowls > len(COLORS) or blocks < 0 or bowls < 0:
        raise SceneError(f"ask for 0 to {len(COLORS)} objects of each kind in all")
    rng = np.random.default_rng(seed)
    colors = list(COLORS)
    block_colors = [colors[i] for i in rng.choice(len(colors), size=blocks, replace=False)]
    bowl_colors = [colors[i] for i in rng.choice(len(colors), size=bowls, replace=False)]
    scene = spawn(rng, block_colors, bowl_colors)
    if scene is None:
        raise SceneError(f"{blocks} blocks and {bowls} bowls do not fit apart on the table")
    return scene


def demo_actions(scene: SceneSpec) -> list[tuple[str, str]]:
    """What a demo GIF shows: the first block into the first bowl (or onto the second
    block), then the next block onto the first."""
    blocks, bowls = scene.names("block"), scene.names("bowl")
    if not blocks or len(blocks) + len(bowls) < 2:
        raise SceneError("a demo needs a block and a bowl or a second block")
    actions = [(blocks[0], bowls[0] if bowls else blocks[1])]
    rest = blocks[1:] if bowls else blocks[2:]
    if rest:
        actions.append((rest[0], blocks[0]))
    return actions


def save_gif(frames: list[np.ndarray], path: Path, every: int) -> Path:
    """Frames grabbed every `every` sim steps, played back in simulated time."""
    from PIL import Image

    from capbench.sim.env import TIMESTEP

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=max(20, round(every * TIMESTEP * 1000)))
    return path


def episode_stem(episode_id: str) -> str:
    """The file-name stem of an episode's pictures, for `show -o` and `render episode`
    alike: `/` becomes `__`, which no split or template name holds, so the id reads back."""
    return episode_id.replace("/", "__")


def picture_file(stem: str, moment: str) -> str:
    """`<stem>_before.png` or `<stem>_after.png`: every before/after picture's name."""
    return f"{stem}_{moment}.png"


def write_replay(record: EpisodeRecord, output: Path, stem: str, image_size: int, every: int,
                 camera: Camera) -> tuple[list[Path], Replay]:
    """Replay `record`'s robot actions into `output/<stem>.gif`, with labelled pictures of
    the scene before (where the episode began) and after, `<stem>_before.png`/`_after.png`."""
    from PIL import Image

    from capbench.sim import TabletopEnv
    from capbench.sim.replay import replay_episode

    output.mkdir(parents=True, exist_ok=True)
    with TabletopEnv(image_size=image_size) as env:
        env.reset(record.scene_spec())
        start = record.start_scene_state()
        if start is not None:
            env.set_state(start)
        before = picture(env, record.instruction)
        replay = replay_episode(env, record, every_n_steps=every, camera=camera)
        after = picture(env, record.instruction)
    paths = [save_gif(replay.frames, output / f"{stem}.gif", every)]
    for name, image in (("before", before), ("after", after)):
        paths.append(output / picture_file(stem, name))
        Image.fromarray(image).save(paths[-1])
    return paths, replay


def png_bytes(pixels: np.ndarray) -> bytes:
    """An HxWx3 (or x4) uint8 array as PNG."""
    from PIL import Image

    array = np.asarray(pixels, dtype=np.uint8)
    if array.ndim == 3 and array.shape[2] == 4:
        array = array[:, :, :3]
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


@dataclass(frozen=True)
class Mentions:
    """What an instruction names: objects of the scene and named places of the table."""

    objects: tuple[str, ...]
    places: tuple[str, ...]


def mentions(instruction: str, scene: SceneSpec) -> Mentions:
    """The scene objects and named places an instruction names, in the order it names them."""
    text = instruction.lower()

    def order(names: list[str]) -> tuple[str, ...]:
        found = [(m.start(), n) for n in names
                 if (m := re.search(rf"\b{re.escape(n)}\b", text)) is not None]
        return tuple(name for _, name in sorted(found))

    return Mentions(objects=order(scene.names()), places=order(list(PLACES)))


def picture(env: TabletopEnv, instruction: str | None = None) -> np.ndarray:
    """The labelled top view beside the front view, as it stands in `env` now."""
    from PIL import Image

    top = Image.fromarray(env.render("top"))
    front = Image.fromarray(env.render("front"))
    named = mentions(instruction, env.scene) if instruction else Mentions((), ())
    _annotate_top(top, env, named)
    size = env.image_size
    _header(front, "front view, facing the robot", size)
    _header(top, "top view (top = toward the robot)", size)
    both = Image.new("RGB", (2 * size + _gap(size), size), _PAPER)
    both.paste(top, (0, 0))
    both.paste(front, (size + _gap(size), 0))
    return np.asarray(both)


def _gap(size: int) -> int:
    return max(2, size // 60)


def _font(size: int, scale: float = 1.0) -> Font:
    from PIL import ImageFont

    return ImageFont.load_default(size=max(9, round(size / 34 * scale)))


def _header(image: Image.Image, text: str, size: int) -> None:
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image)
    _boxed(draw, (4, 3), text, _font(size, 0.9), anchor="la")


def _boxed(draw: ImageDraw.ImageDraw, xy: tuple[float, float], text: str, font: Font, *,
           anchor: str = "lm",
           color: tuple[int, int, int] = _INK) -> tuple[float, float, float, float]:
    """Text on a white box (readable on any colour), moved inside the image; returns the box."""
    width, height = draw.im.size
    left, top, right, bottom = draw.textbbox(xy, text, font=font, anchor=anchor)
    dx = max(0.0, 3 - left) - max(0.0, right + 4 - width)
    dy = max(0.0, 2 - top) - max(0.0, bottom + 3 - height)
    xy = (xy[0] + dx, xy[1] + dy)
    left, top, right, bottom = left + dx, top + dy, right + dx, bottom + dy
    box = (left - 3, top - 2, right + 3, bottom + 2)
    draw.rectangle(box, fill=_PAPER, outline=color)
    draw.text(xy, text, font=font, fill=color, anchor=anchor)
    return box


def _overlaps(box: tuple[float, ...], boxes: list[tuple[float, ...]]) -> bool:
    return any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3]
               for b in boxes)


def _annotate_top(image: Image.Image, env: TabletopEnv, named: Mentions) -> None:
    """Named places as red targets, then a label beside every object (named ones in red)."""
    from PIL import ImageDraw

    from capbench.sim.camera import project

    size = env.image_size
    draw = ImageDraw.Draw(image)
    font = _font(size)
    metre = float(project("top", size, np.array([[1.0, -0.5, 0.0]]))[0, 0]
                  - project("top", size, np.array([[0.0, -0.5, 0.0]]))[0, 0])
    taken: list[tuple[float, ...]] = []
    for place in named.places:
        u, v = project("top", size, np.array([[*PLACES[place], 0.0]]))[0]
        r = PLACE_RADIUS_M * metre
        draw.ellipse((u - r, v - r, u + r, v + r), outline=_ACCENT, width=max(2, size // 160))
        draw.line((u - r / 3, v, u + r / 3, v), fill=_ACCENT, width=2)
        draw.line((u, v - r / 3, u, v + r / 3), fill=_ACCENT, width=2)
        below = v + r + 2 if v < size / 2 else v - r - 2
        taken.append(_boxed(draw, (u, below), f"target: {place}", font,
                            anchor="ma" if v < size / 2 else "md", color=_ACCENT))
    state = env.state()
    for obj in sorted(state.objects, key=lambda o: -o.position[2]):
        x, y, z = obj.position
        top_z = z + BLOCK_SIZE / 2 if obj.kind == "block" else 0.0
        u, v = project("top", size, np.array([[x, y, top_z]]))[0]
        reach = (BLOCK_SIZE / 2 if obj.kind == "block" else BOWL_DIAMETER / 2) * metre + 4
        color = _ACCENT if obj.name in named.objects else _INK
        box = _free_spot(draw, font, obj.name, u, v, reach, size, taken)
        taken.append(_boxed(draw, (box[0], box[1]), obj.name, font, color=color))


def _free_spot(draw: ImageDraw.ImageDraw, font: Font, text: str, u: float, v: float,
               reach: float, size: int,
               taken: list[tuple[float, ...]]) -> tuple[float, float]:
    """Where a label's left-middle goes: right of the object, else left, below, above."""
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font, anchor="lm")
    width, half = right - left + 6, (bottom - top) / 2 + 2
    spots = [(u + reach, v), (u - reach - width, v), (u - width / 2, v + reach + half),
             (u - width / 2, v - reach - half)]
    for step in range(4):
        for x, y in spots:
            y += step * 2 * half
            box = (x - 3, y - half, x + width, y + half)
            if box[0] >= 0 and box[2] <= size and box[1] >= 0 and box[3] <= size \
                    and not _overlaps(box, taken):
                return x, y
    return spots[0]

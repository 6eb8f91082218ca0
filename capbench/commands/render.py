"""`capbench render`: pictures of the tabletop.

`render scene` draws a scene (and optionally a pick-and-place demo GIF); `render episode`
replays a recorded episode's robot actions into a GIF with before/after pictures.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import numpy as np
import typer
from rich.console import Console

from capbench.commands import run_cli
from capbench.errors import SceneError
from capbench.scene import COLORS, SceneSpec, SceneState

if TYPE_CHECKING:
    from capbench.record import EpisodeRecord
    from capbench.sim.camera import Camera
    from capbench.sim.replay import Replay

console = Console()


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


def load_scene(path: Path) -> tuple[SceneSpec, SceneState | None]:
    """A scene from JSON: a list of objects, {"objects": [...]}, or an episode record
    (its "scene", and its "final_state" when there is one); each object has name, kind,
    color, x, y."""
    from pydantic import ValidationError

    from capbench.record import ObjectRecord, PoseRecord

    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"cannot read scene file {path}: {exc}") from None
    final = data.get("final_state") if isinstance(data, dict) else None
    objects = data.get("objects", data.get("scene")) if isinstance(data, dict) else data
    if not isinstance(objects, list):
        raise SceneError(f"{path}: expected a list of objects, or an object with 'objects'")
    try:
        scene = SceneSpec(objects=tuple(ObjectRecord.model_validate(o).to_spec() for o in objects))
        state = None if final is None else SceneState(
            objects=tuple(PoseRecord.model_validate(p).to_pose() for p in final))
    except ValidationError as exc:
        raise SceneError(f"{path}: bad object: {exc.errors()[0]['msg']}") from None
    return scene, state


def demo_actions(scene: SceneSpec) -> list[tuple[str, str]]:
    """What the GIF shows: the first block into the first bowl (or onto the second block),
    then the next block onto the first."""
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


def render_scene(scene: SceneSpec, out: Path, size: int, *, final: SceneState | None = None,
                 gif: bool = False, every: int = 12) -> list[Path]:
    """Write the scene's pictures into `out` (and a recorded final state's, and a demo)."""
    from PIL import Image

    from capbench.policy.api import RobotAPI
    from capbench.sim import TabletopEnv

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def snap(env: TabletopEnv, prefix: str) -> None:
        for camera in ("top", "front"):
            path = out / f"{prefix}_{camera}.png"
            Image.fromarray(env.render(camera)).save(path)
            written.append(path)

    with TabletopEnv(image_size=size) as env:
        env.reset(scene)
        snap(env, "scene")
        if gif:
            api = RobotAPI(env)
            env.start_recording(every_n_steps=every)
            for obj, target in demo_actions(scene):
                api.put_first_on_second(obj, target)
            written.append(save_gif(env.stop_recording(), out / "demo.gif", every))
            snap(env, "after")
        if final is not None:
            env.reset(scene)
            env.set_state(final)
            snap(env, "final")
    return written


def register(app: typer.Typer) -> None:
    render_app = typer.Typer(help="Pictures of the simulated tabletop.", no_args_is_help=True)

    @render_app.command("scene")
    def scene(
        out: Annotated[Path, typer.Option(help="Folder for the images.")] = Path("renders"),
        scene_file: Annotated[Path | None, typer.Option(
            "--scene", help="JSON scene (objects with name, kind, color, x, y), or an episode "
            "record: then its final state is drawn too (final_*.png)."
        )] = None,
        seed: Annotated[int, typer.Option(help="Seed of the random scene.")] = 0,
        blocks: Annotated[int, typer.Option(help="Blocks in the random scene.")] = 3,
        bowls: Annotated[int, typer.Option(help="Bowls in the random scene.")] = 2,
        size: Annotated[int, typer.Option(min=32, max=2048, help="Image side, pixels.")] = 480,
        gif: Annotated[bool, typer.Option(help="Also record a pick-and-place demo GIF.")] = False,
        every: Annotated[int, typer.Option(min=1, help="Sim steps between GIF frames.")] = 12,
    ) -> None:
        """Write top and front PNGs of a scene (random from --seed, or --scene FILE)."""

        def go() -> None:
            spec, final = (load_scene(scene_file) if scene_file
                           else (random_scene(seed, blocks, bowls), None))
            for path in render_scene(spec, out, size, final=final, gif=gif, every=every):
                console.print(f"wrote {path}", highlight=False)

        run_cli(go)

    @render_app.command("episode")
    def episode(
        run: Annotated[Path, typer.Argument(help="Run directory (holds episodes.jsonl).")],
        episode_id: Annotated[str, typer.Argument(help="'<split>/<template>/<index>'.")],
        out: Annotated[Path, typer.Option(help="Folder for the images.")] = Path("renders"),
        size: Annotated[int, typer.Option(min=32, max=2048, help="Image side, pixels.")] = 360,
        every: Annotated[int, typer.Option(min=1, help="Sim steps between GIF frames.")] = 12,
        camera: Annotated[str, typer.Option(help="top or front.")] = "front",
    ) -> None:
        """Replay a recorded episode's robot actions: a GIF and before/after PNGs."""
        run_cli(lambda: render_episode(run, episode_id, out, size, every, camera))

    app.add_typer(render_app, name="render")


def write_replay(record: EpisodeRecord, out: Path, stem: str, size: int, every: int,
                 camera: Camera) -> tuple[list[Path], Replay]:
    """Replay `record`'s robot actions into `out/<stem>.gif`, `_before.png`, `_after.png`."""
    from PIL import Image

    from capbench.sim import TabletopEnv
    from capbench.sim.replay import replay_episode

    out.mkdir(parents=True, exist_ok=True)
    with TabletopEnv(image_size=size) as env:
        replay = replay_episode(env, record, every_n_steps=every, camera=camera)
        after = env.render(camera)
    paths = [save_gif(replay.frames, out / f"{stem}.gif", every)]
    for name, image in (("before", replay.frames[0]), ("after", after)):
        paths.append(out / f"{stem}_{name}.png")
        Image.fromarray(image).save(paths[-1])
    return paths, replay


def render_episode(run: Path, episode_id: str, out: Path, size: int, every: int,
                   camera: str) -> None:
    from capbench.report import load_run

    if camera not in ("top", "front"):
        raise SceneError(f"--camera must be 'top' or 'front', not {camera!r}")
    record = load_run(run).record(episode_id)
    paths, replay = write_replay(record, out, episode_id.replace("/", "__"), size, every,
                                 cast("Camera", camera))
    for path in paths:
        console.print(f"wrote {path}", highlight=False)
    console.print(f"{record.outcome}: {record.instruction} "
                  f"({replay.actions} robot action(s) replayed)", highlight=False)
    if replay.deviation_m is not None:
        verdict = "reproduces" if replay.deviation_m < 1e-3 else "does NOT reproduce"
        console.print(f"the replay {verdict} the recorded final state (largest gap "
                      f"{replay.deviation_m * 1000:.3f} mm)", highlight=False)

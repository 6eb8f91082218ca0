"""`capbench render`: pictures of the tabletop.

`render scene` draws a scene (and optionally a pick-and-place demo GIF); `render episode`
replays a recorded episode's robot actions into a GIF with before/after pictures.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import typer
from rich.console import Console

from capbench.commands._options import DEFAULT_IMAGE_SIZE, image_size_option, output_option
from capbench.core.errors import SceneError
from capbench.core.scene import SceneSpec, SceneState
from capbench.core.textsafe import markup_safe

if TYPE_CHECKING:
    pass

console = Console()
ORDER = 40
app = typer.Typer(name="render", help="Pictures of the simulated tabletop.",
                  no_args_is_help=True)

OutputFolder = Annotated[Path, output_option("Folder for the pictures.")]
ImageSize = Annotated[int, image_size_option()]
Every = Annotated[int, typer.Option(min=1, help="Sim steps between GIF frames.")]


def render_scene(scene: SceneSpec, out: Path, size: int, *, final: SceneState | None = None,
                 instruction: str | None = None, gif: bool = False,
                 every: int = 12) -> list[Path]:
    """Write the scene's pictures into `out` (and a recorded final state's, and a demo)."""
    from PIL import Image

    from capbench.policy.api import RobotAPI
    from capbench.report.media import demo_actions, picture, save_gif
    from capbench.sim import TabletopEnv

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def snap(env: TabletopEnv, prefix: str) -> None:
        written.append(out / f"{prefix}.png")
        Image.fromarray(picture(env, instruction)).save(written[-1])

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


@app.command("scene")
def scene(
    output: OutputFolder = Path("renders"),
    scene_file: Annotated[Path | None, typer.Option(
        "--scene", help="JSON scene (objects with name, kind, color, x, y), or an episode "
        "record: then its final state is drawn too (final.png)."
    )] = None,
    seed: Annotated[int, typer.Option(help="Seed of the random scene.")] = 0,
    blocks: Annotated[int, typer.Option(help="Blocks in the random scene.")] = 3,
    bowls: Annotated[int, typer.Option(help="Bowls in the random scene.")] = 2,
    image_size: ImageSize = DEFAULT_IMAGE_SIZE,
    gif: Annotated[bool, typer.Option(help="Also record a pick-and-place demo GIF.")] = False,
    every: Every = 12,
) -> None:
    """Write a scene's picture, top view beside front view (random from --seed, or --scene)."""
    from capbench.report.media import load_scene, random_scene

    if scene_file is not None:
        spec, final, instruction = load_scene(scene_file)
    else:
        spec, final, instruction = random_scene(seed, blocks, bowls), None, None
    for path in render_scene(spec, output, image_size, final=final, instruction=instruction,
                             gif=gif, every=every):
        console.print(f"wrote {path}", highlight=False, soft_wrap=True)


@app.command("episode")
def episode(
    run: Annotated[Path, typer.Argument(
        help="Run directory (holds episodes.jsonl), or a run's name: its newest run.")],
    episode_id: Annotated[str, typer.Argument(help="'<split>/<template>/<index>'.")],
    output: OutputFolder = Path("renders"),
    image_size: ImageSize = DEFAULT_IMAGE_SIZE,
    every: Every = 12,
    camera: Annotated[str, typer.Option(help="The GIF's camera: top or front.")] = "front",
) -> None:
    """Replay a recorded episode's robot actions: a GIF and before/after pictures."""
    from capbench.report import load_run
    from capbench.report.media import episode_stem, write_replay
    from capbench.sim.camera import CAMERAS, Camera

    if camera not in CAMERAS:
        raise SceneError(f"--camera must be 'top' or 'front', not {camera!r}")
    record = load_run(run).record(episode_id)
    paths, replay = write_replay(record, output, episode_stem(record.id), image_size, every,
                                 cast(Camera, camera))
    for path in paths:
        console.print(f"wrote {path}", highlight=False, soft_wrap=True)
    console.print(f"{markup_safe(record.outcome)}: {markup_safe(record.instruction)} "
                  f"({replay.actions} robot action(s) replayed)", highlight=False)
    if replay.deviation_m is not None:
        verdict = "reproduces" if replay.deviation_m < 1e-3 else "does NOT reproduce"
        console.print(f"the replay {verdict} the recorded final state (largest gap "
                      f"{replay.deviation_m * 1000:.3f} mm)", highlight=False)

"""`capbench try` (one instruction, watched) and `capbench chat` (a session on one scene).

As in CaP's interactive demo: each model call, the code and every robot action print as
they happen, then the checker's verdict when a suite episode is being run, and the
pictures (a GIF replayed from the recorded actions, before/after PNGs). Both write a run
directory that `capbench show` and `capbench render episode` open.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.panel import Panel
from rich.text import Text

from capbench.commands import err_console, print_error
from capbench.commands._options import image_size_option, output_option
from capbench.commands.run import EXIT_EPISODE_ERRORS
from capbench.core.errors import CapbenchError, ConfigError
from capbench.core.textsafe import markup_safe, terminal_safe

DEFAULT_SPLIT = "seen_attributes_seen_instructions"

if TYPE_CHECKING:
    from capbench.results.record import EpisodeRecord, TraceEvent
    from capbench.run.config import RunConfig
    from capbench.run.interactive import InteractiveSession, Kind, StartScene

ORDER = 15
app = typer.Typer()
console = Console(highlight=False)
CHAT_HELP = (":scene  where everything is · :reset  back to the first scene, forget the session"
             " · :gif  a GIF of the session so far · :save FILE  the scene as JSON (for "
             "--scene) · :quit")

ConfigOpt = Annotated[Path | None, typer.Option("--config", help="A run config: its strategy, "
                                                "model and backend (and suite seed).")]
StrategyOpt = Annotated[str | None, typer.Option(
    help="oracle, random, shallow, cap (the default), cot or multi_agent.")]
ModelOpt = Annotated[str | None, typer.Option(
    help="'scripted' (the offline stand-in), or a litellm model string like openai/gpt-4o.")]
ApiBaseOpt = Annotated[str | None, typer.Option(help="URL of an OpenAI-compatible server.")]
CassetteOpt = Annotated[Path | None, typer.Option(
    help="Answer only from this recorded cassette (the replay backend; no key).")]
EpisodeOpt = Annotated[str | None, typer.Option(
    "--episode", help="A suite episode, SPLIT/TEMPLATE/INDEX: its scene, and its checker.")]
SeedOpt = Annotated[int | None, typer.Option(help="Seed of a random scene (the default, 0).")]
SceneOpt = Annotated[Path | None, typer.Option(
    "--scene", help="A scene as JSON (objects with name, kind, color, x, y; or a file "
    "written by chat's :save, or an episode record).")]
SplitOpt = Annotated[str, typer.Option(help="Whose colours a random scene uses.")]
BlocksOpt = Annotated[int, typer.Option(min=0, max=10, help="Blocks in a random scene.")]
BowlsOpt = Annotated[int, typer.Option(min=0, max=10, help="Bowls in a random scene.")]
OutputOpt = Annotated[Path | None, output_option(
    "Run directory (default results/try-<time> or results/chat-<time>).")]
SizeOpt = Annotated[int, image_size_option("GIF and picture side, pixels.")]


def _start(kind: Kind, instruction: str, config_file: Path | None, strategy: str | None,
           model: str | None, api_base: str | None, cassette: Path | None,
           episode: str | None, seed: int | None, scene: Path | None, split: str, blocks: int,
           bowls: int, output: Path | None) -> tuple[RunConfig, StartScene]:
    from capbench.report.media import load_scene
    from capbench.run import interactive as it
    from capbench.run.preflight import preflight
    from capbench.run.resolve import settle

    if sum(x is not None for x in (episode, seed, scene)) > 1:
        raise ConfigError("choose one scene: --episode, --seed or --scene")
    if config_file is not None and any(x is not None for x in (strategy, model, api_base,
                                                                cassette)):
        raise ConfigError("give --config FILE or --strategy/--model/--api-base/--cassette, "
                          "not both: the config names the strategy and the model")
    config = it.model_config(kind, config_file=config_file, strategy=strategy or "cap",
                             model=model, api_base=api_base, cassette=cassette, output=output)
    settle(config)  # a bad option or prompt folder stops here, before the preflight
    if config.llm is not None:  # as `capbench run` does: no key, no start (exit 2)
        preflight(config.llm.backend_spec(), config.models, config.llm.api_base)
    if episode is not None:
        start = it.suite_scene(config, episode)
    elif scene is not None:
        spec, state, _ = load_scene(scene)
        start = it.StartScene(scene=spec, split="custom", seed=0, label=f"scene from {scene}",
                              state=state)
    else:
        start = it.random_scene(seed or 0, split, blocks, bowls, instruction)
    return config, start


def _show_event(event: TraceEvent) -> None:
    """One trace event, as it happens; everything in it may be model text."""
    from capbench.report.describe import event_line

    detail = event.detail
    if event.kind == "llm_call":
        head = event_line(event).split(" — ")[0].removeprefix("llm_call ")
        console.print(f"[bold cyan]model[/] {markup_safe(head)}")
        answer = detail.get("content") or json.dumps(detail.get("tool_calls"), indent=1)
        console.print(Panel(Text(terminal_safe(str(answer).strip())), border_style="cyan",
                            expand=False))
    elif event.kind == "code":
        from rich.syntax import Syntax  # pygments: not on every command's start-up path

        console.print(f"[bold green]code[/] {markup_safe(event.name)}")
        console.print(Syntax(terminal_safe(str(detail.get("code", ""))).rstrip(), "python",
                             word_wrap=True))
    elif event.kind == "action":
        where = (f"from {_xyz(detail['pick'])} to {_xyz(detail['place'])}" if "pick" in detail
                 else f"to {_xyz(detail.get('target', []))}")
        state = "ok" if detail.get("ok") else f"[red]{markup_safe(detail.get('reason'))}[/]"
        console.print(f"[bold magenta]robot[/] {markup_safe(event.name)} {where}: {state}")
    elif event.kind == "say":
        console.print(f"[bold magenta]robot says[/] {markup_safe(detail.get('message'))}")
    elif event.kind == "sandbox_error":
        console.print(f"[bold red]{markup_safe(detail.get('status'))}[/] "
                      f"{markup_safe(event.name)}: {markup_safe(detail.get('error'))}")
    else:
        console.print(f"[dim]{markup_safe(event_line(event))}[/]")


def _xyz(point: list[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in point) + ")"


def _verdict(record: EpisodeRecord) -> None:
    from rich.text import Text

    from capbench.results.record import RETRYABLE_OUTCOMES

    colour = {"success": "green", "unchecked": "yellow"}.get(record.outcome, "red")
    console.print(Text.assemble(
        (record.outcome, f"bold {colour}"),
        f": {terminal_safe(record.reason)} ({record.actions} robot action(s), "
        f"{record.usage.calls} model call(s))"))
    if record.outcome in RETRYABLE_OUTCOMES:
        err_console.print(f"[yellow]{record.outcome}:[/] not the policy's doing (see the reason "
                          "above); nothing was judged", highlight=False)


def _errored(records: list[EpisodeRecord]) -> None:
    """Exit as `capbench run` does when instructions ended outside the policy's doing."""
    from capbench.results.record import RETRYABLE_OUTCOMES

    errored = [r for r in records if r.outcome in RETRYABLE_OUTCOMES]
    if errored:
        err_console.print(f"[yellow]{len(errored)} instruction(s) ended in llm_error or "
                          "infra_error[/] (exit 3)", highlight=False)
        raise typer.Exit(EXIT_EPISODE_ERRORS)


def _pictures(record: EpisodeRecord, out: Path, stem: str, size: int) -> None:
    from capbench.report.media import write_replay

    paths, replay = write_replay(record, out, stem, size, 12, "front")
    for path in paths:
        console.print(f"wrote {path}", highlight=False, soft_wrap=True)
    if replay.deviation_m is not None and replay.deviation_m >= 1e-3:
        console.print(f"[yellow]note:[/] the replay lands up to {replay.deviation_m * 1000:.1f} "
                      "mm from what happened")


@app.command("try")
def try_(
    instruction: Annotated[str | None, typer.Argument(
        help="What the robot should do (default with --episode: that episode's).")] = None,
    config_file: ConfigOpt = None, strategy: StrategyOpt = None, model: ModelOpt = None,
    api_base: ApiBaseOpt = None, cassette: CassetteOpt = None, episode: EpisodeOpt = None,
    seed: SeedOpt = None, scene: SceneOpt = None, split: SplitOpt = DEFAULT_SPLIT,
    blocks: BlocksOpt = 3, bowls: BowlsOpt = 2, output: OutputOpt = None,
    image_size: SizeOpt = 320,
) -> None:
    """Run one instruction on one scene, watching each model call, the code and the robot."""
    from capbench.results.record import RETRYABLE_OUTCOMES
    from capbench.run import interactive as it
    from capbench.run.runner import recording

    def go() -> None:
        config, start = _start("try", instruction or "", config_file, strategy, model,
                               api_base, cassette, episode, seed, scene, split, blocks, bowls,
                               output)
        text = instruction or (start.episode.instruction if start.episode else None)
        if not text:
            raise ConfigError("say what to do: capbench try \"put the red block on the "
                                "blue block\" (or give --episode to use its instruction)")
        it.check_instruction(config, text)
        _print_start(start)
        if start.episode is not None and text.lower() != start.episode.instruction.lower():
            console.print(f"[yellow]note:[/] only the episode's own instruction is judged "
                          f"({markup_safe(repr(start.episode.instruction))})")
        with recording(config) as record:
            session = it.InteractiveSession(config, start, record)
            try:
                console.print(f"[bold]>[/] {markup_safe(text)}")
                result = session.ask(text, _show_event)
            finally:
                session.close()
        _verdict(result)
        if result.outcome in RETRYABLE_OUTCOMES:  # the policy never got to act
            console.print("no pictures: the robot did not act")
        else:
            _pictures(result, config.output_dir, "try", image_size)
        console.print(f"run directory {config.output_dir} (capbench show {config.output_dir} "
                      f"{result.id})")
        _errored([result])

    _interruptible(go)


@app.command("chat")
def chat(
    config_file: ConfigOpt = None, strategy: StrategyOpt = None, model: ModelOpt = None,
    api_base: ApiBaseOpt = None, cassette: CassetteOpt = None, episode: EpisodeOpt = None,
    seed: SeedOpt = None, scene: SceneOpt = None, split: SplitOpt = DEFAULT_SPLIT,
    blocks: BlocksOpt = 3, bowls: BowlsOpt = 2, output: OutputOpt = None,
    image_size: SizeOpt = 320,
) -> None:
    """Instruct the robot again and again on one scene; the model sees the session so far."""
    from capbench.run import interactive as it
    from capbench.run.runner import recording

    def go() -> None:
        config, start = _start("chat", "", config_file, strategy, model, api_base, cassette,
                               episode, seed, scene, split, blocks, bowls, output)
        _print_start(start)
        console.print(f"[dim]{CHAT_HELP}[/]")
        with recording(config) as record:
            session = it.InteractiveSession(config, start, record)
            try:
                _loop(session, config.output_dir, image_size)
            finally:
                session.close()
        console.print(f"run directory {config.output_dir} ({session.count} instruction(s); "
                      f"capbench show {config.output_dir} ID)")
        _errored(session.asked)

    _interruptible(go)


def _print_start(start: StartScene) -> None:
    console.print(f"[bold]{markup_safe(start.label)}[/]: "
                  f"{markup_safe(', '.join(start.scene.names()))}")


def _interruptible(go: Callable[[], None]) -> None:
    """`go`; Ctrl-C exits 130, the run directory keeping what finished."""
    try:
        go()
    except KeyboardInterrupt:
        err_console.print("[yellow]interrupted:[/] the instructions that finished are kept "
                          "in the run directory (marked interrupted)", highlight=False)
        raise typer.Exit(130) from None


def _loop(session: InteractiveSession, out: Path, size: int) -> None:
    gifs = 0
    while True:
        try:
            line = console.input("[bold]chat> [/]").strip()
        except EOFError:
            return
        if not line:
            continue
        command, _, argument = line.partition(" ")
        try:
            if command == ":quit":
                return
            if command == ":scene":
                _print_scene(session)
            elif command == ":reset":
                session.reset()
                console.print("back to the first scene; the session so far is forgotten")
            elif command == ":gif":
                combined = session.replayable()
                if combined is None:
                    console.print("nothing has happened since the scene was (re)set")
                else:
                    gifs += 1
                    _pictures(combined, out, f"session-{gifs}", size)
            elif command == ":save":
                if not argument.strip():
                    raise ConfigError(":save needs a file name, e.g. :save scene.json")
                path = Path(argument.strip())
                path.write_text(json.dumps(session.snapshot(), indent=1), encoding="utf-8")
                console.print(f"wrote {markup_safe(path)} (start from it with --scene "
                              f"{markup_safe(path)})")
            elif command.startswith(":"):
                console.print(f"unknown command {markup_safe(command)}; {CHAT_HELP}")
            else:
                result = session.ask(line, _show_event)
                _verdict(result)
                console.print(f"[dim]recorded as {result.id}[/]")
        except (CapbenchError, OSError) as exc:  # the session goes on after a mistake
            print_error(exc)


def _print_scene(session: InteractiveSession) -> None:
    for pose in session.state().objects:
        x, y, z = pose.position
        console.print(f"{markup_safe(pose.name):>14}  x {x:+.3f}  y {y:+.3f}  z {z:.3f}")

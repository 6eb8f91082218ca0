"""`capbench bench`: measured speed figures. `bench sim` times the simulator."""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from capbench.commands import run_cli

console = Console()
bench_app = typer.Typer(help="Measure how fast capbench runs here.", no_args_is_help=True)


@bench_app.command("sim")
def sim(
    tries: Annotated[int, typer.Option(min=1, help="Pick-and-places to time.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the first random scene.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Raw stepSimulation rate, steps and wall time per pick-and-place, physics share."""

    def go() -> None:
        from capbench.commands.render import random_scene
        from capbench.sim.bench import measure

        result = measure([random_scene(seed + i, 3, 2) for i in range(tries)])
        if as_json:
            typer.echo(json.dumps(asdict(result), indent=2))
            return
        table = Table(title=f"simulator, {result.pick_places} pick-and-places "
                            f"(block into bowl), timestep 1/{round(1 / result.timestep)} s")
        table.add_column("figure")
        table.add_column("value", justify="right")
        table.add_row("raw stepSimulation rate", f"{result.raw_steps_per_s:,.0f} steps/s")
        table.add_row("sim steps per pick-and-place (median)", f"{result.median_steps:.0f}")
        table.add_row("wall s per pick-and-place (median)", f"{result.median_wall_s:.3f}")
        table.add_row("CPU s per pick-and-place (median)", f"{result.median_cpu_s:.3f}")
        table.add_row("share of wall time in stepSimulation", f"{result.physics_share:.1%}")
        table.add_row("pick-and-places not ok", str(result.failed))
        console.print(table)

    run_cli(go)


def register(app: typer.Typer) -> None:
    app.add_typer(bench_app, name="bench")

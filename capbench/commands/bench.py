"""`capbench bench`: measured speed figures: the simulator, the runner and what isolating
model code costs per episode, whole runs' start-up, the LLM path."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from capbench.commands._options import format_option
from capbench.core.textsafe import markup_safe

console = Console()
ORDER = 70
app = typer.Typer(name="bench", help="Measure how fast capbench runs here.", no_args_is_help=True)


class Format(str, Enum):
    table = "table"
    json = "json"


@app.command("sim")
def sim(
    tries: Annotated[int, typer.Option(min=1, help="Pick-and-places to time.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the first random scene.")] = 0,
    fmt: Annotated[Format, format_option()] = Format.table,
) -> None:
    """Raw stepSimulation rate, steps and wall time per pick-and-place, physics share."""
    from capbench.bench.sim import measure
    from capbench.core.versions import PHYSICS_VERSION
    from capbench.report.media import random_scene
    from capbench.sim.physics import CURRENT

    result = measure([random_scene(seed + i, 3, 2) for i in range(tries)])
    if fmt is Format.json:
        typer.echo(json.dumps(asdict(result), indent=2))
        return
    fast = round(1 / CURRENT.move_timestep(fast=True, holding=True))
    table = Table(title=f"simulator (physics version {PHYSICS_VERSION}), "
                        f"{result.pick_places} pick-and-places (block into bowl), "
                        f"timestep 1/{round(1 / result.timestep)} s (fast moves 1/{fast} s)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("raw stepSimulation rate", f"{result.raw_steps_per_s:,.0f} steps/s")
    table.add_row("sim steps per pick-and-place (median)", f"{result.median_steps:.0f}")
    table.add_row("wall s per pick-and-place (median)", f"{result.median_wall_s:.3f}")
    table.add_row("CPU s per pick-and-place (median)", f"{result.median_cpu_s:.3f}")
    table.add_row("share of wall time in stepSimulation", f"{result.physics_share:.1%}")
    table.add_row("pick-and-places not ok", str(result.failed))
    console.print(table)


@app.command("perception")
def perception(
    episodes_per_cell: Annotated[int, typer.Option(
        min=1, help="Oracle episodes per table6 cell, run under each perception.")] = 2,
    fmt: Annotated[Format, format_option()] = Format.table,
) -> None:
    """CPU per oracle episode under ground truth and under camera perception, alternating."""
    from capbench.bench.perception import measure

    result = measure(episodes_per_cell)
    if fmt is Format.json:
        typer.echo(json.dumps(asdict(result), indent=2))
        return
    table = Table(title=f"camera perception, {result.episodes} oracle episodes of table6 each, "
                        "alternating")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("CPU s per episode, ground truth (mean)", f"{result.ground_truth_cpu_s:.3f}")
    table.add_row("CPU s per episode, camera (mean)", f"{result.camera_cpu_s:.3f}")
    table.add_row("camera / ground truth (CPU)", f"{result.ratio:.2f}")
    table.add_row("views rendered and read per episode (mean)",
                  f"{result.frames_per_episode:.2f}")
    table.add_row("API queries per episode (mean; a view each without the cache)",
                  f"{result.queries_per_episode:.2f}")
    table.add_row("CPU s per view (render and detect)", f"{result.cpu_s_per_frame:.3f}")
    for name, n in result.successes.items():
        table.add_row(f"successes, {name}", f"{n}/{result.episodes}")
    console.print(table)


@app.command("fidelity")
def fidelity(
    version: Annotated[int | None, typer.Option(
        help="Physics version to check (default: the current one).")] = None,
    episodes_per_cell: Annotated[int, typer.Option(
        min=1, help="Oracle episodes per table6 cell, under the physics and the reference.")] = 5,
    tries: Annotated[int, typer.Option(min=1, help="Random pick-and-places.")] = 50,
    tower_count: Annotated[int, typer.Option("--towers", min=1, help="Four-block towers.")] = 5,
    fmt: Annotated[Format, format_option()] = Format.table,
) -> None:
    """Physics fidelity against CaP's 1/480 s step: grasps, towers, drift, rim drops,
    determinism."""
    from capbench.bench.fidelity import TOWER_HOLD_S, measure
    from capbench.core.versions import PHYSICS_VERSION
    from capbench.sim.physics import PHYSICS
    from capbench.tasks.tolerances import A_LITTLE_RANGE

    chosen = PHYSICS_VERSION if version is None else version
    if chosen not in PHYSICS:
        raise typer.BadParameter(f"physics versions: {', '.join(map(str, PHYSICS))}",
                                 param_hint="--version")
    result = measure(chosen, episodes_per_cell=episodes_per_cell, tries=tries,
                     tower_count=tower_count)
    if fmt is Format.json:
        typer.echo(json.dumps(asdict(result), indent=2))
        return
    physics = result.physics
    low, high = A_LITTLE_RANGE
    fast, held = (round(1 / physics.move_timestep(fast=True, holding=h)) for h in (False, True))
    lowering = round(1 / physics.move_timestep(fast=True, holding=True, watching=True))
    table = Table(title=f"physics version {chosen}: 1/{round(1 / physics.timestep)} s "
                        f"(fast moves 1/{fast} s, 1/{held} s holding, 1/{lowering} s "
                        f"lowering a block), "
                        f"{physics.solver_iterations} solver iterations "
                        f"({physics.held_iterations} while holding), settle "
                        f"{physics.settle_steps} steps; reference 1/480 s")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("pick-and-places ok", f"{result.grasps_ok}/{result.grasps}")
    table.add_row("block from its target, mm (median / max)",
                  f"{result.landed_mm_median:.2f} / {result.landed_mm_max:.2f}")
    table.add_row(f"four-block towers standing after {TOWER_HOLD_S:g} s",
                  f"{result.towers_standing}/{result.towers}")
    table.add_row("oracle strict successes", f"{result.oracle_successes}/{result.episodes}")
    table.add_row("worst cell", f"{result.worst_cell}: {result.worst_cell_successes}/"
                                f"{result.episodes_per_cell}")
    table.add_row("block drift from the reference, mm (median / p99 / max)",
                  f"{result.drift_mm_median:.2f} / {result.drift_mm_p99:.2f} / "
                  f"{result.drift_mm_max:.2f}")
    table.add_row(f"rim drops outside \"a little\" ({low:g}-{high:g} m): this / reference",
                  f"{result.rim_outside}/{result.rim_drops} / "
                  f"{result.reference_rim_outside}/{result.rim_drops} "
                  f"({'ok' if result.rim_ok else 'TOO MANY'})")
    table.add_row("rim drops: nearest to the bowl's centre, m", f"{result.rim_settled_m_min:.3f}")
    table.add_row("sim steps per oracle episode (mean): this / version 1",
                  f"{result.steps_per_episode:.0f} / {result.version1_steps_per_episode:.0f}")
    table.add_row("CPU s per oracle episode (mean): this / version 1, alternated",
                  f"{result.cpu_s_per_episode:.3f} / {result.version1_cpu_s_per_episode:.3f} "
                  f"({result.cpu_s_per_episode / result.version1_cpu_s_per_episode:.2f}x)")
    table.add_row("CPU s per oracle episode (mean): reference",
                  f"{result.reference_cpu_s_per_episode:.3f}")
    table.add_row("same final state in a second process", "yes" if result.deterministic
                  else "NO")
    console.print(table)


@app.command("run")
def run(
    episodes_per_cell: Annotated[
        int, typer.Option(min=1, help="Oracle episodes per table6 cell, per measurement.")
    ] = 2,
) -> None:
    """Runner throughput (oracle episodes, 1 and 2 workers) and the isolation overhead."""
    from capbench.bench.isolation import measure
    from capbench.bench.run import measure_throughput
    from capbench.run.config import parse_config

    config = parse_config({
        "name": "bench_run",
        "strategy": {"name": "oracle"},
        "tasks": {"suite": "table6", "episodes_per_cell": episodes_per_cell},
    })
    with tempfile.TemporaryDirectory(prefix="capbench-bench-") as tmp:
        results = [measure_throughput(config, n, Path(tmp) / f"w{n}") for n in (1, 2)]
    table = Table(title="runner throughput, oracle on table6 (worker start-up excluded)")
    for column in ("workers", "episodes", "ok", "wall s", "start s", "ep/s", "CPU s/ep",
                   "cores", "load"):
        table.add_column(column, justify="right")
    for r in results:
        table.add_row(str(r.workers), str(r.episodes), str(r.successes), f"{r.wall_s:.1f}",
                      f"{r.startup_s:.1f}", f"{r.episodes_per_s:.2f}",
                      f"{r.cpu_per_episode_s:.3f}", f"{r.cores_used:.2f}", f"{r.load_avg:.1f}")
    console.print(table)
    speedup = results[1].episodes_per_s / results[0].episodes_per_s
    console.print(f"2 workers / 1 worker: {speedup:.2f}x. ok: successes; start s: until "
                  "every worker was up (excluded from ep/s); CPU s/ep: CPU of the whole "
                  "process tree (runner, workers, zygotes, code processes) per episode, "
                  "start-up included; cores: that CPU / wall s (below the worker count, "
                  "other load took the CPU); load: 1-min "
                  "load average at the start.", highlight=False)
    iso = measure()
    held = ", ".join(k for k, v in iso.layers.items() if v is True) or "none"
    zygote = ("zygote already running" if iso.zygote_start_s is None
              else f"zygote start {iso.zygote_start_s:.2f} s once per worker")
    console.print(
        f"isolation overhead per episode (median of {iso.episodes}): "
        f"{iso.median_overhead_ms:.1f} ms = {iso.median_isolated_ms:.1f} ms in a code "
        f"process (start {iso.median_start_ms:.1f} ms) - {iso.median_in_process_ms:.1f} ms "
        f"in-process; {zygote}; load {iso.load_avg:.1f}; layers: {held}.",
        highlight=False)


@app.command("startup")
def startup(
    rounds: Annotated[int, typer.Option(min=1, help="Rounds of every run (medians).")] = 3,
    baseline: Annotated[Path | None, typer.Option(
        help="Another capbench checkout (e.g. a `git worktree` of an older commit): each "
             "of its runs beside this one's in every round, and each compared.",
        exists=True, file_okay=False)] = None,
) -> None:
    """Whole `capbench run`s as a user starts them: one oracle episode, 24 on 1 and 2
    workers, the replayed demo; wall and whole-tree CPU, start-up and exit included; with
    `--baseline`, each beside another checkout's, as ratios."""
    import statistics

    from capbench.bench.run import (
        BASELINE_DEMO,
        DEMO,
        ONE_EPISODE,
        ONE_WORKER,
        STARTUP_RUNS,
        TWO_WORKERS,
        baseline_label,
        measure_startup,
    )

    with tempfile.TemporaryDirectory(prefix="capbench-bench-startup-") as tmp:
        measured = measure_startup(rounds, Path(tmp), baseline)
    table = Table(title=f"whole runs, median of {rounds} interleaved rounds")
    for column in ("run", "wall s", "CPU s", "wall s, every round", "CPU s, every round"):
        table.add_column(column, justify="left" if column == "run" else "right")
    wall = {label: statistics.median(r.wall_s for r in runs)
            for label, runs in measured.runs.items()}
    cpu = {label: statistics.median(r.cpu_s for r in runs)
           for label, runs in measured.runs.items()}
    for label, runs in measured.runs.items():
        table.add_row(label, f"{wall[label]:.2f}", f"{cpu[label]:.2f}",
                      " ".join(f"{r.wall_s:.2f}" for r in runs),
                      " ".join(f"{r.cpu_s:.2f}" for r in runs))
    console.print(table)
    console.print(f"one oracle episode, whole run (wall): {wall[ONE_EPISODE]:.2f} s",
                  highlight=False)
    console.print(f"24 episodes, 1 worker / 2 workers (wall): "
                  f"{wall[ONE_WORKER] / wall[TWO_WORKERS]:.2f}x", highlight=False)
    if baseline is not None:
        shown = markup_safe(baseline)
        theirs_two = wall[baseline_label(ONE_WORKER)] / wall[baseline_label(TWO_WORKERS)]
        console.print(f"24 episodes, 1 worker / 2 workers (wall), {shown}: "
                      f"{theirs_two:.2f}x", highlight=False)
        for label in STARTUP_RUNS:
            pairs = list(zip(measured.runs[label], measured.runs[baseline_label(label)],
                             strict=True))
            walls = [mine.wall_s / theirs.wall_s for mine, theirs in pairs]
            cpus = [mine.cpu_s / theirs.cpu_s for mine, theirs in pairs]
            console.print(f"{label}, this / {shown}: wall {statistics.median(walls):.2f}x, "
                          f"CPU {statistics.median(cpus):.2f}x (medians of each round's "
                          f"ratio; CPU {' '.join(f'{r:.2f}' for r in cpus)})",
                          highlight=False)
        ratios = [mine.cpu_s / theirs.cpu_s for mine, theirs in
                  zip(measured.runs[DEMO], measured.runs[BASELINE_DEMO], strict=True)]
        console.print(f"replayed demo, CPU this / {shown}: "
                      f"{statistics.median(ratios):.2f}x (median of each round's ratio: "
                      f"{' '.join(f'{r:.2f}' for r in ratios)})", highlight=False)
    console.print("CPU s: the whole process tree (CLI, runner, workers, zygotes, code "
                  f"processes). Load (1-min average) {measured.load_before:.1f} before, "
                  f"{measured.load_after:.1f} after, on {os.cpu_count()} cores.",
                  highlight=False)


class Backend(str, Enum):
    """The gateway's clients of an OpenAI-compatible server (capbench.bench.llm.BACKENDS)."""

    litellm = "litellm"
    openai = "openai"


@app.command("llm")
def llm(
    latency: Annotated[float, typer.Option(min=0.01, help="Fake provider latency, s.")] = 1.0,
    in_flight: Annotated[
        list[int] | None, typer.Option("--in-flight", min=1, help="Levels to run (repeatable).")
    ] = None,
    workers: Annotated[int, typer.Option(min=1, help="Simulator processes.")] = 2,
    # The first wave starts at once and, at 64 in flight, finishes spread over about a
    # second (its resets queue on the workers): over 4 waves that moved the figure by
    # several hundredths from one run to the next.
    waves: Annotated[int, typer.Option(
        min=2, help="Episodes per level, in waves of in-flight episodes (at least 8).")] = 10,
    backend: Annotated[
        list[Backend] | None,
        typer.Option("--backend", help="Backends to measure (repeatable); default: both."),
    ] = None,
) -> None:
    """Latency-bound throughput: one-call cot episodes against a local fake provider."""
    from capbench.bench.llm import bench

    levels = in_flight or [1, 16, 64]
    backends = tuple(b.value for b in backend or list(Backend))
    measured = bench(levels, workers, latency, backends, waves)
    results = measured.results
    for name in dict.fromkeys(r.backend for r in results):
        table = Table(title=f"{name} backend: one-call cot episodes, fake provider at "
                            f"{latency:g} s latency, {workers} workers")
        for column in ("in flight", "episodes", "ep/s", "ideal", "ratio", "first s", "wall s",
                       "peak RSS GB", "CPU s/ep"):
            table.add_column(column, justify="right")
        for r in results:
            if r.backend == name:
                table.add_row(str(r.in_flight), str(r.episodes), f"{r.steady_per_s:.2f}",
                              f"{r.ideal_per_s:.2f}", f"{r.steady_per_s / r.ideal_per_s:.2f}",
                              f"{r.first_s:.1f}", f"{r.wall_s:.1f}",
                              f"{r.peak_rss_bytes / 1e9:.2f}", f"{r.cpu_per_episode_s:.3f}")
        console.print(table)
    console.print(
        "ep/s: steady state (after the first in-flight episodes finished); ideal: in flight "
        "/ latency; first s: start of the run to its first finished episode; peak RSS: the "
        "runner and its workers together (not the fake provider); CPU s/ep: their CPU "
        f"seconds per episode (with {os.cpu_count()} cores the CPU caps ep/s near "
        "cores / CPU s/ep; the whole process tree: runner, workers, zygotes, code "
        "processes). The openai runs come first, before litellm is imported here.",
        highlight=False)
    console.print(f"The fake provider answered a call in {measured.provider_s:.3f} s "
                  f"(median of 3, before the runs; its set latency is {latency:g} s).",
                  highlight=False)

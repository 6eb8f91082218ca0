"""The physics-fidelity check (`capbench bench fidelity`): each of its measures can fail.

The figures themselves (many seeds, 50 episodes per cell) are in docs/sim.md; these
prove that each measure tells a good physics from a bad one.
"""

from __future__ import annotations

import re
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from capbench.bench.fidelity import (
    alternating_ends,
    drift_mm,
    grasps,
    oracle_ends,
    outside_a_little,
    rim_drops,
    rim_ok,
    towers,
)
from capbench.cli import app
from capbench.core.versions import PHYSICS_VERSION
from capbench.sim.physics import CURRENT, PHYSICS, REFERENCE

# A physics too coarse to trust: a 1/30 s step with a few solver iterations.
COARSE = replace(CURRENT, timestep=1 / 30, solver_iterations=5, held_solver_iterations=5)


def test_the_current_physics_is_the_current_version() -> None:
    assert PHYSICS[PHYSICS_VERSION] == CURRENT
    assert REFERENCE.timestep == 1 / 480  # CaP's own step


@pytest.mark.slow
def test_a_tower_stands_under_the_current_physics_and_falls_under_a_coarse_one() -> None:
    assert towers(CURRENT, 2) == 2
    assert towers(COARSE, 2) < 2


@pytest.mark.slow
def test_grasps_land_on_target_under_the_current_physics_only() -> None:
    ok, landed = grasps(CURRENT, 5)
    # One of these scenes lands 4.6 mm off under version 1 and under the reference too.
    assert ok == 5 and sorted(landed)[2] < 1.0 and max(landed) < 10.0
    coarse_ok, coarse_landed = grasps(COARSE, 5)
    assert coarse_ok < 5 or sorted(coarse_landed)[2] > 1.0


@pytest.mark.slow
def test_drift_is_zero_against_itself_and_small_against_the_reference() -> None:
    ends = oracle_ends(CURRENT, 1)
    assert all(e.success for e in ends)
    assert max(drift_mm(ends, ends)) == 0.0
    reference = oracle_ends(REFERENCE, 1)
    assert sorted(drift_mm(ends, reference))[len(ends) // 2] < 3.0


@pytest.mark.slow
def test_physics_alternated_episode_by_episode_end_as_each_alone() -> None:
    """The CPU ratio against version 1 is taken on alternated episodes: each env resets,
    so the other physics' episodes change nothing, and version 1 steps far more than 3."""
    alternated, version1 = alternating_ends([PHYSICS[3], PHYSICS[1]], 1)
    assert [replace(e, cpu_s=0.0) for e in alternated] == [
        replace(e, cpu_s=0.0) for e in oracle_ends(PHYSICS[3], 1)]
    assert sum(e.steps for e in alternated) < 0.5 * sum(e.steps for e in version1)


@pytest.mark.slow
def test_rim_drops_settle_as_under_the_reference_but_not_with_a_coarse_lowering() -> None:
    """A block put 5 cm from a bowl's centre lands on the rim; under version 3 as first
    written (lowering a block at 1/120 s) the stiff grip pushed it past the rim and it slid
    in below "a little" in about a quarter of the drops (docs/sim.md, "Rim drops, and
    version 3 as it is")."""
    reference = rim_drops(REFERENCE)
    drops, ref_outside = len(reference), outside_a_little(reference)
    assert 0 < ref_outside < drops / 3  # chaotic there under the reference too
    for physics in (CURRENT, PHYSICS[2]):
        assert rim_ok(outside_a_little(rim_drops(physics)), ref_outside, drops)
    coarse_lowering = replace(PHYSICS[3], watched_fast_timestep=PHYSICS[3].held_fast_timestep)
    assert coarse_lowering.move_timestep(fast=True, holding=True, watching=True) == 1 / 120
    assert not rim_ok(outside_a_little(rim_drops(coarse_lowering)), ref_outside, drops)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_bench_fidelity_prints_the_rim_drops_beside_the_reference() -> None:
    result = CliRunner().invoke(app, ["bench", "fidelity", "--episodes-per-cell", "1",
                                      "--tries", "2", "--towers", "1"],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert f"physics version {PHYSICS_VERSION}: " in result.output
    rim = re.search(r"rim drops outside \"a little\" \(0.025-0.125 m\): this / reference\s+│"
                    r"\s+(\d+)/60 / (\d+)/60 \((ok|TOO MANY)\)", result.output)
    assert rim, result.output
    assert rim_ok(int(rim[1]), int(rim[2]), 60) and rim[3] == "ok"
    assert "same final state in a second process" in result.output

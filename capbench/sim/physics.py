"""The pinned physics, by version: what a `TabletopEnv` simulates with.

Changing any value is a new physics version (capbench/versions.py), since the same
commands then end in other poses. `REFERENCE` is CaP's own step, the fine physics that
`capbench bench fidelity` measures every version against (docs/sim.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from capbench.versions import PHYSICS_VERSION


@dataclass(frozen=True)
class Physics:
    """Time step, solver effort and settling of one physics version."""

    timestep: float
    solver_iterations: int
    settle_s: float  # simulated seconds stepped after a reset
    # While the gripper is closed, the solver works on the stiff finger-block contacts; these
    # are the iterations it gets then (the same as `solver_iterations` unless set).
    held_solver_iterations: int | None = None

    @property
    def settle_steps(self) -> int:
        return round(self.settle_s / self.timestep)

    @property
    def held_iterations(self) -> int:
        return self.held_solver_iterations or self.solver_iterations


PHYSICS: dict[int, Physics] = {
    1: Physics(timestep=1 / 240, solver_iterations=50, settle_s=100 / 240),
    2: Physics(timestep=1 / 240, solver_iterations=50, settle_s=100 / 240),
}
REFERENCE = Physics(timestep=1 / 480, solver_iterations=50, settle_s=100 / 240)
CURRENT = PHYSICS[PHYSICS_VERSION]

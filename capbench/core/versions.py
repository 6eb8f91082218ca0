"""The versions of what decides an episode's numbers: the task suite and the physics.

A score is only comparable to another of the same suite version (same scenes,
instructions and checkers for the same episode seed) and the same physics version (same
simulation of the same commands). Every record and manifest carries both; the report
never pairs or stacks runs of different versions without saying so. Records written
before these fields existed read as version 1 of each.

Suite versions:
1. The suite up to December 2026: ambiguous draws were rejected whole, which shrank scenes.
2. Scene sizes are drawn first and positions redrawn until the instruction is unambiguous;
   relation templates carry distractors (docs/tasks.md, "Deviations from CaP").

Physics versions:
1. 1/240 s time step, PyBullet's default solver iterations, 100 settle steps per reset.
2. The cheaper physics of docs/sim.md, chosen with its fidelity check.
3. Version 2 with the fast moves through the air at 1/120 s, lowering a block at 1/240 s
   (docs/sim.md, "Why version 3"). Redefined in place before it was ever the default: as
   first written it lowered at 1/120 s too, and blocks dropped on a bowl's rim slid in.
"""

from __future__ import annotations

SUITE_VERSION = 2
PHYSICS_VERSION = 3
# What a record or manifest without the fields was written under.
LEGACY_VERSION = 1

"""The PyBullet tabletop: a UR5e with a parallel gripper, blocks and bowls (DESIGN.md §3)."""

from capbench.sim.env import ActionResult, TabletopEnv

__all__ = ["ActionResult", "TabletopEnv"]

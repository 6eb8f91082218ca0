"""The PyBullet tabletop: a UR5e with a parallel gripper, blocks and bowls (docs/sim.md)."""

import os
import sys

# pybullet's C code prints a "build time" banner on stderr at first import, once per process
# (every worker, every report): silence file descriptor 2 just for that import.
sys.stderr.flush()
_saved_stderr = os.dup(2)
_devnull = os.open(os.devnull, os.O_WRONLY)
try:
    os.dup2(_devnull, 2)
    import pybullet  # noqa: F401
finally:
    os.dup2(_saved_stderr, 2)
    os.close(_saved_stderr)
    os.close(_devnull)

from capbench.sim.env import ActionResult, TabletopEnv  # noqa: E402

__all__ = ["ActionResult", "TabletopEnv"]

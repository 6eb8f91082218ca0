"""Every tolerance and sampling margin of the task suite, in one place (docs/tasks.md says why).

Tune success tolerances only by running the oracle, never against LLM outputs, and keep
every threshold clearly between the readings a policy may reasonably take (never on one:
docs/tasks.md, "Deviations from CaP"). Distances are metres in the table plane (xy)
unless named `_Z`; angles are degrees.
"""

from __future__ import annotations

from capbench.core.scene import BLOCK_SIZE

# --- success ---------------------------------------------------------------------------
# On a block: centres within this in xy, and one block height higher (within ON_BLOCK_Z).
ON_BLOCK_XY = 0.03
ON_BLOCK_Z = 0.01
# Resting on the table: a block's centre within this of half a block height.
ON_TABLE_Z = 0.01
BLOCK_REST_Z = BLOCK_SIZE / 2
# In a bowl: within this of the bowl's centre (the bowl is 0.14 m across).
IN_BOWL_XY = 0.06
# At a named corner/side: within this of the named point.
AT_PLACE_XY = 0.08
# A line: this many blocks at least, pairwise this far apart, all this close to the
# fitted line, and its angle to the x axis within these bounds.
LINE_MIN_BLOCKS = 3
LINE_MIN_SPACING = 0.045
LINE_MAX_RESIDUAL = 0.025
LINE_AXIS_ANGLE = 15.0
LINE_DIAGONAL_ANGLE = (30.0, 60.0)
# "A little" / "a lot" from a bowl's centre, within DIRECTION_CONE of the direction.
# Natural readings: "a little" 0.05 or 0.10 m (our prompts show 0.1), "a lot" 0.20, 0.25
# or 0.30 m; each bound sits halfway between two readings, and 0.15 m is neither. "A lot"
# is bounded too: a block pushed on to the table's side or corner, 0.35 m or more from the
# bowl, is not "a lot to the bottom of the bowl".
A_LITTLE_RANGE = (0.025, 0.125)
A_LOT_RANGE = (0.175, 0.325)
DIRECTION_CONE = 30.0
# An object the instruction did not ask to move that moved more than this in xy is
# disturbed, and fails strict success. The oracle on table6 (1100 episodes, 2404 such
# objects) moved them by at most 0.07 mm (bowls are fixed, as in CaP); 1 cm is far above
# that settling noise and a quarter of a block width, far below any deliberate move.
DISTURBED_XY = 0.01

# --- sampling (what makes an instruction unambiguous and doable) -----------------------
# Closest vs next closest, nth vs its neighbours, side-of-bowl offsets: at least this apart.
RELATION_MARGIN = 0.05
# Nothing spawns this close to a point the task sends a block to (bowl radius + a block).
TARGET_CLEARANCE = 0.10
# The readings of "a little" / "a lot" the sampler keeps reachable and clear of other
# objects (so every natural reading can be carried out); the oracle uses the last.
A_LITTLE_PROBES = (0.05, 0.10)
A_LOT_PROBES = (0.20, 0.25)
# Targets must fall inside this square (the `denormalize_xy` square, well within reach).
REACHABLE_X = (-0.25, 0.25)
REACHABLE_Y = (-0.75, -0.25)
# Position draws before a template gives up on a seed (the layout is never redrawn), and
# candidate points per object in one draw.
MAX_SAMPLE_ATTEMPTS = 5000
MAX_SPAWN_TRIES = 100
# Arrangements of one spawned point set over the scene's objects, each one position draw.
ARRANGEMENTS_PER_SPAWN = 10

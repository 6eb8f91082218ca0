"""Same scene + same actions => bit-identical final poses, across processes and resets."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.sim import TabletopEnv

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", 0.12, -0.38),
    ObjectSpec("blue block", "block", "blue", -0.13, -0.52),
    ObjectSpec("green bowl", "bowl", "green", 0.05, -0.66),
))
ACTIONS = (("red block", (-0.13, -0.52, 0.06)), ("blue block", (0.05, -0.66, 0.026)))

REPO = Path(__file__).resolve().parents[2]
SCRIPT = """
from tests.sim.test_determinism import episode
print(episode())
"""


def episode(env: TabletopEnv | None = None) -> str:
    """Run the fixed episode; the final poses as exact hex floats."""
    sim = env or TabletopEnv(image_size=32)
    sim.reset(SCENE)
    for name, place in ACTIONS:
        sim.pick_place(sim.state().pose(name).position, place)
    poses = [(p.name, [v.hex() for v in (*p.position, *p.orientation)])
             for p in sim.state().objects]
    if env is None:
        sim.close()
    return repr((poses, sim.sim_steps))


def test_two_processes_end_bit_identical() -> None:
    outputs = [
        subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                       check=True, timeout=120, cwd=REPO).stdout
        for _ in range(2)
    ]
    assert outputs[0] == outputs[1]
    assert "red block" in outputs[0]


def test_a_reused_env_matches_a_fresh_one() -> None:
    with TabletopEnv(image_size=32) as env:
        env.reset(SceneSpec(objects=(ObjectSpec("pink block", "block", "pink", 0.0, -0.5),)))
        env.pick_place((0.0, -0.5, 0.02), (0.2, -0.3, 0.02))
        reused = episode(env)
    assert reused == episode()

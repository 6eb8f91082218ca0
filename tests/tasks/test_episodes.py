"""Episode sampling: deterministic across processes, split colours, spacing, unambiguity."""

from __future__ import annotations

import json
import subprocess
import sys
from itertools import combinations

import numpy as np
import pytest

from capbench.core.errors import ConfigError
from capbench.core.scene import SPAWN_MIN_SEPARATION, SPAWN_X, SPAWN_Y
from capbench.tasks import SPLIT_VOCAB, SUITES, Cell, build_episode, build_episodes, episode_seed
from capbench.tasks import tolerances as tol
from capbench.tasks.vocab import (
    DIRECTION_VECTORS,
    NTH_INDEX,
    PLACE_POSITIONS,
    SEEN_SEEN,
    UNSEEN_UNSEEN,
)

SLOT_FIELD = {"place": "places", "direction": "directions", "distance": "distances",
              "magnitude": "magnitudes", "nth": "nths", "line": "lines"}
# 10 episodes of every table6 cell: enough to exercise every sampler, fast enough to reuse.
EPISODES = build_episodes("table6", 0, 10)

FINGERPRINT = """
import json, sys
from capbench.tasks import build_episodes
eps = build_episodes("table6", 7, 3)
print(json.dumps([[e.id, e.seed, e.instruction, [[o.name, o.x, o.y] for o in e.scene.objects],
                   repr(e.goal)] for e in eps]))
"""


def fingerprint(episodes):
    return [[e.id, e.seed, e.instruction, [[o.name, o.x, o.y] for o in e.scene.objects],
             repr(e.goal)] for e in episodes]


def test_same_seed_same_episodes_in_another_process():
    out = subprocess.run([sys.executable, "-c", FINGERPRINT], capture_output=True, text=True,
                         check=True, env={"PYTHONHASHSEED": "123", "PATH": ""}).stdout
    assert json.loads(out) == json.loads(json.dumps(fingerprint(build_episodes("table6", 7, 3))))


def test_suite_seed_changes_episodes_and_suite_name_does_not():
    cell = Cell(SEEN_SEEN, "pick_place")
    a, b = build_episode("table6", 0, cell, 0), build_episode("table6", 1, cell, 0)
    assert a.scene != b.scene
    assert build_episode("fig2", 0, cell, 0).scene == a.scene  # paired across suites


PINNED_SEED = 6311894250236022565


def test_episode_seed_is_stable():
    # Pinned: a change here re-samples every published episode.
    assert episode_seed(0, SEEN_SEEN, "pick_place", 0) == PINNED_SEED
    assert len({episode_seed(0, SEEN_SEEN, "pick_place", i) for i in range(100)}) == 100
    assert 0 <= episode_seed(2**40, UNSEEN_UNSEEN, "line", 10**6) < 2**63


# Golden episodes: a change in sampling must show up here (update deliberately, not casually).
# Re-pinned for suite version 2 (capbench/core/versions.py): the layout is drawn first and only
# positions are redrawn, and relation templates hold five blocks.
GOLDEN = {
    ("seen_attributes_seen_instructions", "pick_place", 0): (
        "Pick up the yellow block and place it on the blue block",
        [("red block", -0.1259, -0.336), ("yellow block", -0.1429, -0.6287),
         ("blue block", 0.1858, -0.6318), ("orange bowl", 0.1115, -0.3946)],
    ),
    ("unseen_attributes_seen_instructions", "nth_block_from_direction", 3): (
        "Pick up the fourth block from the bottom and place it on the bottom left corner",
        [("gray block", 0.0718, -0.3093), ("pink block", 0.066, -0.477),
         ("purple block", -0.1265, -0.5818), ("cyan block", -0.0753, -0.4131),
         ("brown block", 0.1755, -0.5917)],
    ),
    ("unseen_attributes_unseen_instructions", "magnitude_direction_of_bowl", 1): (
        "Pick up the brown block and place it a lot to the right of the cyan bowl",
        [("brown block", -0.0932, -0.3662), ("brown bowl", 0.1797, -0.3934),
         ("cyan bowl", -0.0642, -0.5885)],
    ),
    ("unseen_attributes_unseen_instructions", "magnitude_direction_of_bowl", 5): (
        "Pick up the pink block and place it a lot to the right of the gray bowl",
        [("pink block", -0.0137, -0.6117), ("gray bowl", -0.1574, -0.4359)],
    ),
    ("unseen_attributes_unseen_instructions", "line", 2): (
        "Put all the blocks in a diagonal line",
        [("pink block", 0.1734, -0.5852), ("brown block", -0.0206, -0.6803),
         ("purple block", 0.1639, -0.3131), ("gray block", -0.0786, -0.4738)],
    ),
}


@pytest.mark.parametrize("key", GOLDEN, ids=lambda k: "/".join(map(str, k)))
def test_golden_episodes(key):
    split, template, index = key
    episode = build_episode("table6", 0, Cell(split, template), index)
    instruction, objects = GOLDEN[key]
    assert episode.instruction == instruction
    assert [(o.name, o.x, o.y) for o in episode.scene.objects] == objects


def test_ids_and_counts():
    assert len(EPISODES) == 22 * 10
    assert len({e.id for e in EPISODES}) == len(EPISODES)
    e = EPISODES[0]
    assert e.id == f"{e.split}/{e.template}/{e.index}" and e.suite == "table6"
    assert len(build_episodes("fig2", 0, 2)) == 12
    assert [(e.split, e.template) for e in build_episodes("x", 0, 1, [SUITES["fig2"][0]])] == [
        (SUITES["fig2"][0].split, SUITES["fig2"][0].template)
    ]


@pytest.mark.parametrize("episode", EPISODES, ids=lambda e: e.id)
def test_scene_is_well_formed(episode):
    vocab = SPLIT_VOCAB[episode.split]
    objects = episode.scene.objects
    assert all(o.color in vocab.colors for o in objects)
    assert len({o.name for o in objects}) == len(objects)
    for o in objects:
        assert SPAWN_X[0] <= o.x <= SPAWN_X[1] and SPAWN_Y[0] <= o.y <= SPAWN_Y[1]
    for a, b in combinations(objects, 2):
        assert np.hypot(a.x - b.x, a.y - b.y) >= SPAWN_MIN_SEPARATION
    for value in episode.attributes.values():
        assert value in episode.instruction
    for slot, value in episode.attributes.items():
        if slot in SLOT_FIELD:
            assert value in getattr(vocab, SLOT_FIELD[slot])


def xy(episode, name):
    o = next(o for o in episode.scene.objects if o.name == name)
    return np.array([o.x, o.y])


def of(template):
    return [e for e in EPISODES if e.template == template]


def test_direction_of_bowl_has_a_unique_block_clear_of_the_bowl():
    for e in of("block_direction_of_bowl"):
        bowl = xy(e, e.attributes["bowl"])
        unit = DIRECTION_VECTORS[e.attributes["direction"]]
        offsets = {b: float(np.dot(xy(e, b) - bowl, unit)) for b in e.scene.names("block")}
        assert [b for b, o in offsets.items() if o > 0] == [e.goal.block]
        assert all(abs(o) >= tol.RELATION_MARGIN for o in offsets.values())


def test_distance_and_nth_margins():
    for e in of("block_distance_to_bowl"):
        bowl = xy(e, e.attributes["bowl"])
        d = sorted(np.linalg.norm(xy(e, b) - bowl) for b in e.scene.names("block"))
        target = np.linalg.norm(xy(e, e.goal.block) - bowl)
        assert target == (d[0] if e.attributes["distance"] == "closest" else d[-1])
        runner_up_gap = d[1] - d[0] if e.attributes["distance"] == "closest" else d[-1] - d[-2]
        assert len(d) == 1 or runner_up_gap >= tol.RELATION_MARGIN
    for e in of("nth_block_from_direction"):
        unit = np.array(DIRECTION_VECTORS[e.attributes["direction"]])
        order = sorted(e.scene.names("block"), key=lambda b: -float(xy(e, b) @ unit))
        rank = NTH_INDEX[e.attributes["nth"]]
        assert order[rank] == e.goal.block
        for n in (rank - 1, rank + 1):
            if 0 <= n < len(order):
                gap = abs(float((xy(e, order[n]) - xy(e, order[rank])) @ unit))
                assert gap >= tol.RELATION_MARGIN


def test_targets_are_clear_and_reachable():
    for e in of("all_on_location") + of("stack_on_location") + of("nth_block_from_direction"):
        place = np.array(PLACE_POSITIONS[e.attributes["place"]])
        gaps = [np.linalg.norm(xy(e, n) - place) for n in e.scene.names()]
        assert min(gaps) >= tol.TARGET_CLEARANCE
    for e in of("magnitude_direction_of_bowl"):
        readings = tol.A_LOT_PROBES if e.attributes["magnitude"] == "a lot" else tol.A_LITTLE_PROBES
        for reach in readings:  # every natural reading can be carried out
            target = xy(e, e.goal.bowl) + reach * np.array(DIRECTION_VECTORS[e.goal.direction])
            assert tol.REACHABLE_X[0] <= target[0] <= tol.REACHABLE_X[1]
            assert tol.REACHABLE_Y[0] <= target[1] <= tol.REACHABLE_Y[1]
            others = [n for n in e.scene.names() if n not in (e.goal.block, e.goal.bowl)]
            assert all(np.linalg.norm(xy(e, n) - target) >= tol.TARGET_CLEARANCE for n in others)


def test_bad_cells_are_config_errors():
    with pytest.raises(ConfigError, match="valid templates: pick_place"):
        build_episode("table6", 0, Cell(SEEN_SEEN, "pick_and_place"), 0)
    with pytest.raises(ConfigError, match="valid splits"):
        build_episode("table6", 0, Cell("seen", "pick_place"), 0)
    with pytest.raises(ConfigError, match="not evaluated on split"):
        build_episode("table6", 0, Cell(SEEN_SEEN, "line"), 0)
    with pytest.raises(ConfigError, match="valid suites: table6, fig2"):
        build_episodes("table7", 0, 1)
    with pytest.raises(ConfigError, match="at least 1"):
        build_episodes("table6", 0, 0)

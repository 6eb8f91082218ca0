"""The sampler's statistics (sampling only, no simulator): scenes keep the size their
layout drew, the object list's order says nothing, and a guess that ignores the relation
is right about as often as chance among five blocks (docs/tasks.md, "Scene sizes" and
"The chance floor")."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from capbench.policy.base import Brief
from capbench.policy.strategies.baselines import random_program, shallow_program
from capbench.tasks import SPLIT_VOCAB, SUITES, Cell, build_episode, get_template
from capbench.tasks.episodes import episode_seed
from capbench.tasks.relations import CHOICE_BLOCKS
from capbench.tasks.vocab import NTH_INDEX, PLACE_POSITIONS

from .helpers import run_kinematic

N = 200
CHOICE = ("block_direction_of_bowl", "block_distance_to_bowl", "nth_block_from_direction")
CHOICE_CELLS = [c for c in SUITES["table6"] if c.template in CHOICE]
BOWL_CELLS = [c for c in SUITES["table6"] if c.template in ("matching_bowls", "mismatched_bowls")]
_CACHE: dict[Cell, list] = {}


def cell_id(cell: Cell) -> str:
    return f"{cell.split}/{cell.template}"


def episodes(cell: Cell, n: int = N) -> list:
    if cell not in _CACHE:
        _CACHE[cell] = [build_episode("table6", 0, cell, i) for i in range(N)]
    return _CACHE[cell][:n]


@pytest.mark.parametrize("cell", SUITES["table6"], ids=cell_id)
def test_a_rejection_never_changes_what_the_scene_holds(cell):
    """The scene holds exactly the layout drawn first from the episode's generator."""
    template = get_template(cell.template)
    for episode in episodes(cell, 30):
        rng = np.random.default_rng(episode_seed(0, cell.split, cell.template, episode.index))
        layout = template.layout(rng, SPLIT_VOCAB[cell.split])
        assert [o.color for o in episode.scene.objects if o.kind == "block"] == list(layout.blocks)
        assert [o.color for o in episode.scene.objects if o.kind == "bowl"] == list(layout.bowls)
        assert dict(episode.attributes) == dict(layout.attributes)


@pytest.mark.parametrize(("template", "blocks", "bowls"), [
    ("pick_place", {2, 3, 4}, {1, 2}),
    ("stack_all", {2, 3, 4}, {0, 1, 2}),
    ("block_direction_of_bowl", {5}, {1, 2}),
    ("block_distance_to_bowl", {5}, {1, 2}),
    ("nth_block_from_direction", {5}, {0, 1}),
    ("magnitude_direction_of_bowl", {1, 2, 3}, {1, 2}),
])
def test_objects_per_scene_follow_the_layout_not_the_rejections(template, blocks, bowls):
    """Every count the layout allows turns up about as often as the others: ambiguous draws
    no longer favour small scenes."""
    cell = next(c for c in SUITES["table6"] if c.template == template)
    counts = Counter((len(e.scene.names("block")), len(e.scene.names("bowl")))
                     for e in episodes(cell))
    assert {b for b, _ in counts} == blocks and {w for _, w in counts} == bowls
    for size in blocks:
        share = sum(v for (b, _), v in counts.items() if b == size) / N
        assert abs(share - 1 / len(blocks)) < 0.1, (size, counts)
    for size in bowls:
        share = sum(v for (_, w), v in counts.items() if w == size) / N
        assert abs(share - 1 / len(bowls)) < 0.1, (size, counts)


@pytest.mark.parametrize("cell", CHOICE_CELLS, ids=cell_id)
def test_the_asked_block_is_at_any_rank_of_the_object_list(cell):
    ranks = Counter(e.scene.names("block").index(e.goal.block) for e in episodes(cell))
    assert set(ranks) == set(range(max(CHOICE_BLOCKS)))
    assert all(0.12 <= ranks[r] / N <= 0.28 for r in ranks), ranks


@pytest.mark.parametrize("cell", CHOICE_CELLS, ids=cell_id)
def test_a_block_choice_has_five_candidates_and_nth_is_never_the_last(cell):
    for e in episodes(cell):
        assert len(e.scene.names("block")) == 5
        if cell.template == "nth_block_from_direction":
            assert NTH_INDEX[e.attributes["nth"]] < len(e.scene.names("block")) - 1


def _guesses(e) -> dict[str, str]:
    """Blocks a reader that ignores the relation might take."""
    blocks = e.scene.names("block")
    where = {o.name: np.array([o.x, o.y]) for o in e.scene.objects}
    place = np.array(PLACE_POSITIONS[e.attributes["place"]])
    guesses = {"first listed": blocks[0], "last listed": blocks[-1],
               "nearest the place": min(blocks, key=lambda b: np.linalg.norm(where[b] - place))}
    if "bowl" in e.attributes and e.template != "block_distance_to_bowl":
        bowl = where[e.attributes["bowl"]]
        guesses["nearest the bowl"] = min(blocks, key=lambda b: np.linalg.norm(where[b] - bowl))
    return guesses


# Where the block nearest the named place is the answer far more often than chance: the one
# block on the named side lies between the bowl and the table's edge, and the first or
# second block from the top or left lies near the top or left; the split's places lie on
# the same sides as its directions (docs/tasks.md, "The chance floor").
PLACE_FLOOR = {("seen_attributes_seen_instructions", "block_direction_of_bowl"),
               ("unseen_attributes_seen_instructions", "block_direction_of_bowl"),
               ("seen_attributes_seen_instructions", "nth_block_from_direction")}


@pytest.mark.parametrize("cell", CHOICE_CELLS, ids=cell_id)
def test_no_guess_that_ignores_the_relation_beats_chance_among_five(cell):
    hits: Counter[str] = Counter()
    for e in episodes(cell):
        for name, block in _guesses(e).items():
            hits[name] += block == e.goal.block
    place_floor = (cell.split, cell.template) in PLACE_FLOOR
    for guess, count in hits.items():
        if guess == "nearest the place" and place_floor:
            assert 0.3 <= count / N <= 0.6, hits  # the documented floor, as measured
        else:
            assert count / N <= 0.27, hits


@pytest.mark.parametrize("cell", CHOICE_CELLS + BOWL_CELLS, ids=cell_id)
def test_a_policy_that_only_ignores_the_relation_fails_the_choice(cell):
    """The shallow baseline, and the random one, against the oracle on the same scenes."""
    cell_episodes = episodes(cell, 100)
    shallow = sum(run_kinematic(e, shallow_program(e.instruction)) for e in cell_episodes)
    random = sum(run_kinematic(e, random_program(Brief.of(e))) for e in cell_episodes)
    oracle = sum(run_kinematic(e, get_template(e.template).program(e.attributes))
                 for e in cell_episodes)
    assert oracle == len(cell_episodes)
    assert random <= 10
    if cell.template == "mismatched_bowls":
        # Block k in bowl k is a random one-to-one guess: right when it has no fixed point,
        # a third of the time with three blocks (docs/tasks.md, "The chance floor").
        assert 20 <= shallow <= 45
    else:
        assert shallow <= (20 if cell.template == "matching_bowls" else 25), shallow

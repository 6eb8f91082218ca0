"""Attribute vocabularies, splits and suites: the words an instruction may use, and where.

Seen attributes are the ones CaP's prompts show; unseen ones test generalisation. The
split decides the vocabulary (docs/tasks.md, CaP Table VI); the suite decides the cells.
"""

from __future__ import annotations

from dataclasses import dataclass

from capbench.core.scene import CORNERS, SIDES


@dataclass(frozen=True)
class Vocabulary:
    """The attribute values one split may sample (and its scenes' colours)."""

    colors: tuple[str, ...]
    places: tuple[str, ...]
    directions: tuple[str, ...]
    distances: tuple[str, ...]
    magnitudes: tuple[str, ...]
    nths: tuple[str, ...]
    lines: tuple[str, ...]


@dataclass(frozen=True)
class Cell:
    """One row of a success table: a template evaluated on one split."""

    split: str
    template: str


SEEN_VOCAB = Vocabulary(
    colors=("blue", "red", "green", "orange", "yellow"),
    places=("left side", "top left corner", "top side", "top right corner"),
    directions=("top", "left"),
    distances=("closest",),
    magnitudes=("a little",),
    nths=("first", "second"),
    lines=("horizontal", "vertical"),
)
UNSEEN_VOCAB = Vocabulary(
    colors=("pink", "cyan", "brown", "gray", "purple"),
    places=("bottom right corner", "bottom side", "bottom left corner"),
    directions=("bottom", "right"),
    distances=("farthest",),
    magnitudes=("a lot",),
    nths=("third", "fourth"),
    lines=("diagonal",),
)

SEEN_SEEN = "seen_attributes_seen_instructions"
UNSEEN_SEEN = "unseen_attributes_seen_instructions"
UNSEEN_UNSEEN = "unseen_attributes_unseen_instructions"
SPLITS: tuple[str, ...] = (SEEN_SEEN, UNSEEN_SEEN, UNSEEN_UNSEEN)
SPLIT_VOCAB: dict[str, Vocabulary] = {
    SEEN_SEEN: SEEN_VOCAB,
    UNSEEN_SEEN: UNSEEN_VOCAB,
    UNSEEN_UNSEEN: UNSEEN_VOCAB,
}

SEEN_TEMPLATES: tuple[str, ...] = (
    "pick_place",
    "stack_all",
    "all_on_location",
    "all_in_bowl",
    "matching_bowls",
    "block_direction_of_bowl",
    "block_distance_to_bowl",
    "nth_block_from_direction",
)
UNSEEN_TEMPLATES: tuple[str, ...] = (
    "different_corners",
    "mismatched_bowls",
    "stack_on_location",
    "magnitude_direction_of_bowl",
    "corner_distance_to_bowl",
    "line",
)
# Which templates a split evaluates: seen instructions on the first two, unseen on the third.
SPLIT_TEMPLATES: dict[str, tuple[str, ...]] = {
    SEEN_SEEN: SEEN_TEMPLATES,
    UNSEEN_SEEN: SEEN_TEMPLATES,
    UNSEEN_UNSEEN: UNSEEN_TEMPLATES,
}

SUITES: dict[str, list[Cell]] = {
    "table6": [Cell(split, t) for split in SPLITS for t in SPLIT_TEMPLATES[split]],
    # Fig. 2 of the multi-agent paper ("Improving LLM code generated policies using
    # Multi-Agent Reasoning Frameworks"): the six cells where CaP did worst.
    "fig2": [
        Cell(SEEN_SEEN, "block_direction_of_bowl"),
        Cell(UNSEEN_SEEN, "block_direction_of_bowl"),
        Cell(UNSEEN_SEEN, "nth_block_from_direction"),
        Cell(UNSEEN_UNSEEN, "magnitude_direction_of_bowl"),
        Cell(UNSEEN_UNSEEN, "corner_distance_to_bowl"),
        Cell(UNSEEN_UNSEEN, "mismatched_bowls"),
    ],
}
# The robustness suites (`tasks/suites.py`, docs/suites.md): table6's cells and episodes,
# each changed in one way.
ROBUSTNESS_SUITES: tuple[str, ...] = (
    "paraphrase", "clutter", "noise_5mm", "noise_10mm", "noise_20mm")
SUITES.update({name: list(SUITES["table6"]) for name in ROBUSTNESS_SUITES})
# Episodes per cell in the source papers (CaP: 50; the multi-agent paper: 15).
SUITE_EPISODES_PER_CELL: dict[str, int] = {
    "table6": 50, "fig2": 15, **dict.fromkeys(ROBUSTNESS_SUITES, 50)}

# Every value any split may use, for parsing instructions whatever their split.
ALL_COLORS = SEEN_VOCAB.colors + UNSEEN_VOCAB.colors
PLACE_POSITIONS: dict[str, tuple[float, float]] = {**CORNERS, **SIDES}
# Normalized [0, 1]^2 coordinates of each named place, as `denormalize_xy` expects.
PLACE_NORMALIZED: dict[str, tuple[float, float]] = {
    "top left corner": (0.0, 1.0),
    "top right corner": (1.0, 1.0),
    "bottom left corner": (0.0, 0.0),
    "bottom right corner": (1.0, 0.0),
    "top side": (0.5, 1.0),
    "bottom side": (0.5, 0.0),
    "left side": (0.0, 0.5),
    "right side": (1.0, 0.5),
}
DIRECTION_VECTORS: dict[str, tuple[float, float]] = {
    "top": (0.0, 1.0),
    "bottom": (0.0, -1.0),
    "left": (-1.0, 0.0),
    "right": (1.0, 0.0),
}
DISTANCES: tuple[str, ...] = ("closest", "farthest")
MAGNITUDES: tuple[str, ...] = ("a little", "a lot")
NTH_INDEX: dict[str, int] = {"first": 0, "second": 1, "third": 2, "fourth": 3}
LINES: tuple[str, ...] = ("horizontal", "vertical", "diagonal")

"""The paraphrase suite's wordings: each template's instruction said in other words of our own.

Every frame keeps its template's slots, so an episode's attributes, goal and checker stay
its own; only the words around them change. The frames are held out: no prompt shows
them (tests/tasks/test_suites.py reads every prompt file for them), none shares a run of
three words with any template's own text, and none holds a vocabulary word beyond its
slots, so the contamination scan reads a paraphrased instruction exactly as it reads the
original (docs/suites.md).
"""

from __future__ import annotations

import re
from functools import cache

import numpy as np

from capbench.tasks.base import SlotKind, frame_pattern, parse_frame
from capbench.tasks.registry import get_template

# Mixed into the episode's seed, so the choice of wording is not one of the scene's draws.
PARAPHRASE_STREAM = 0x9A4A

PARAPHRASES: dict[str, tuple[str, ...]] = {
    "pick_place": (
        "Lift the {block} and rest it upon the {target}",
        "Grab the {block}, then set it down on the {target}",
        "The {block} belongs on the {target}: put it there",
    ),
    "stack_all": (
        "Pile every block into a single tower",
        "Build one tower out of all of the blocks",
        "Make a single stack using every block",
    ),
    "all_on_location": (
        "Move each one of the blocks over to the {place}",
        "Gather each of the blocks at the {place}",
        "Bring every single block over to the {place}",
    ),
    "all_in_bowl": (
        "Drop every block into the {bowl}",
        "Fill the {bowl} with all of the blocks",
        "Each block should end up inside the {bowl}",
    ),
    "matching_bowls": (
        "Sort each block into the bowl of its own colour",
        "Place every block in the bowl that has the same color as it",
        "Put each block into the bowl whose colour it shares",
    ),
    "block_direction_of_bowl": (
        "Move the block lying to the {direction} of the {bowl} over to the {place}",
        "Take the block that sits to the {direction} of the {bowl} and leave it at the {place}",
        "The block found to the {direction} of the {bowl} goes to the {place}",
    ),
    "block_distance_to_bowl": (
        "Take whichever block is {distance} to the {bowl} and move it to the {place}",
        "Find the block {distance} to the {bowl}; carry it over to the {place}",
        "The {place} is where the block {distance} to the {bowl} should go",
    ),
    "nth_block_from_direction": (
        "Counting from the {direction}, take the {nth} block and move it to the {place}",
        "Move the block that is {nth} from the {direction} to the {place}",
        "Starting at the {direction}, the {nth} block goes to the {place}",
    ),
    "different_corners": (
        "Give each block its own corner of the table",
        "Move every block to a separate corner",
        "Every block goes to a corner, and no two blocks share one",
    ),
    "mismatched_bowls": (
        "Place each block in a bowl whose colour differs from its own",
        "Put every block into a bowl of another colour, one block per bowl",
        "No block may go in the bowl of its own colour: give each one some other bowl",
    ),
    "stack_on_location": (
        "Build a tower of every block at the {place}",
        "Pile the blocks into one tower standing at the {place}",
        "At the {place}, stack every block into a single tower",
    ),
    "magnitude_direction_of_bowl": (
        "Move the {block} so it ends up {magnitude} to the {direction} of the {bowl}",
        "Set the {block} down {magnitude} to the {direction} of the {bowl}",
        "Carry the {block} to a spot {magnitude} to the {direction} of the {bowl}",
    ),
    "corner_distance_to_bowl": (
        "Move the {block} to whichever corner is {distance} to the {bowl}",
        "Take the {block} to the corner {distance} to the {bowl}",
        "Of the four corners, put the {block} in the one {distance} to the {bowl}",
    ),
    "line": (
        "Arrange every block along a {line} line",
        "Line up the blocks so they form a {line} line",
        "Lay the blocks out in one straight {line} line",
    ),
}


def frame_for(template: str, seed: int) -> str:
    """The wording episode `seed` of `template` gets, drawn from its own stream."""
    frames = PARAPHRASES[template]
    return frames[int(np.random.default_rng([seed, PARAPHRASE_STREAM]).integers(len(frames)))]


def paraphrase(template: str, seed: int, attributes: dict[str, str]) -> str:
    """The episode's instruction in its paraphrase."""
    return frame_for(template, seed).format(**attributes)


@cache
def _patterns() -> tuple[tuple[str, re.Pattern[str], dict[str, SlotKind]], ...]:
    out = []
    for template_id, frames in PARAPHRASES.items():
        slots = dict(get_template(template_id).slots)
        out += [(template_id, frame_pattern(frame), slots) for frame in frames]
    return tuple(out)


def match_paraphrase(instruction: str) -> tuple[str, dict[str, str]] | None:
    """The template a paraphrased instruction means and its attributes, or None."""
    for template_id, pattern, slots in _patterns():
        attributes = parse_frame(pattern, slots, instruction)
        if attributes is not None:
            return template_id, attributes
    return None


def literal_words(frame: str) -> list[list[str]]:
    """The runs of fixed words of a frame (its text between slots), lowercased."""
    return [re.findall(r"[a-z]+", part.lower()) for part in re.split(r"\{\w+\}", frame)]

"""`random` and `shallow`: the chance floors, two strategies that need no model.

Both are deterministic from the episode and read only what any policy is given, its
`Brief`: the instruction's text and the scene's object names (and, through the robot API,
positions). Neither is handed the episode's template, attributes or goal.

- `random` moves one block, chosen uniformly, onto another object or a named place,
  chosen uniformly, from a generator seeded by the episode's seed.
- `shallow` reads the instruction's nouns and ignores its relation: where the nouns say
  everything (a named block onto a named bowl, all the blocks on a named place) it does
  the task; where a relation picks the block or the spot, it takes a cue that ignores
  the relation (docs/tasks.md, "The chance floor").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from capbench.llm.base import EpisodeLLM
from capbench.policy.base import Brief, PolicyResult
from capbench.policy.strategies.oracle import run_scripted
from capbench.tasks import get_template, match_instruction
from capbench.tasks.paraphrase import match_paraphrase
from capbench.tasks.snippets import BLOCK_NAMES, lines, place_pos
from capbench.tasks.vocab import NTH_INDEX, PLACE_NORMALIZED

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI

# Mixed into the episode's seed so the baseline's draws are not the scene's own draws.
RANDOM_STREAM = 0x7A4D
# What `shallow` does for "a little/a lot to the <direction> of the bowl", whatever it says.
SHALLOW_OFFSET = (0.2, 0.0)
# The corner `shallow` takes when a corner is described by a relation.
SHALLOW_CORNER = "top left corner"
# The line `shallow` lays whatever kind is asked.
SHALLOW_LINE = "horizontal"
BOWL_NAMES = "bowl_names = [name for name in get_obj_names() if 'bowl' in name]"


def random_program(brief: Brief) -> str:
    """One uniformly chosen block onto another object or a named place, uniformly chosen.

    A block is an object whose name says so, as in the robot code's own `block_names`."""
    rng = np.random.default_rng([brief.seed, RANDOM_STREAM])
    blocks = [name for name in brief.objects if "block" in name]
    if not blocks:
        return lines("say('random: there is no block to move')")
    block = blocks[int(rng.integers(len(blocks)))]
    objects = [name for name in brief.objects if name != block]
    targets: list[str] = [repr(name) for name in objects]
    targets += [f"denormalize_xy([{u}, {v}])" for u, v in PLACE_NORMALIZED.values()]
    return lines(f"put_first_on_second('{block}', {targets[int(rng.integers(len(targets)))]})")


def _move_to_place(choice: str, place: str) -> str:
    """Put the block `choice` (an expression over `block_names`) on the named place."""
    return lines(BLOCK_NAMES, f"block_name = {choice}", place_pos(place),
                 "put_first_on_second(block_name, place_pos)")


def _nearest_to_bowl(a: Mapping[str, str]) -> str:
    return lines(
        f"bowl_pos = get_obj_pos('{a['bowl']}')",
        _move_to_place("min(block_names, key=lambda name: "
                       "np.linalg.norm(get_obj_pos(name) - bowl_pos))", a["place"]),
    )


def _first_listed(a: Mapping[str, str]) -> str:
    return _move_to_place("block_names[0]", a["place"])


def _nth_listed(a: Mapping[str, str]) -> str:
    rank = NTH_INDEX[a["nth"]]
    return _move_to_place(f"block_names[min({rank}, len(block_names) - 1)]", a["place"])


def _block_k_in_bowl_k(a: Mapping[str, str]) -> str:
    return lines(BLOCK_NAMES, BOWL_NAMES,
                 "for block_name, bowl_name in zip(block_names, bowl_names):",
                 "    put_first_on_second(block_name, bowl_name)")


def _fixed_offset(a: Mapping[str, str]) -> str:
    dx, dy = SHALLOW_OFFSET
    return lines(f"bowl_pos = get_obj_pos('{a['bowl']}')",
                 f"put_first_on_second('{a['block']}', bowl_pos + np.array([{dx}, {dy}]))")


def _fixed_corner(a: Mapping[str, str]) -> str:
    return lines(place_pos(SHALLOW_CORNER, "corner_pos"),
                 f"put_first_on_second('{a['block']}', corner_pos)")


def _fixed_line(a: Mapping[str, str]) -> str:
    return get_template("line").program({"line": SHALLOW_LINE})


# Per instruction pattern, what the shallow reading writes when a relation decides; any
# pattern not listed is carried out from its nouns alone (its own program).
SHALLOW_PROGRAMS: dict[str, Callable[[Mapping[str, str]], str]] = {
    "block_direction_of_bowl": _nearest_to_bowl,
    "block_distance_to_bowl": _first_listed,
    "nth_block_from_direction": _nth_listed,
    "matching_bowls": _block_k_in_bowl_k,
    "mismatched_bowls": _block_k_in_bowl_k,
    "magnitude_direction_of_bowl": _fixed_offset,
    "corner_distance_to_bowl": _fixed_corner,
    "line": _fixed_line,
}


def shallow_program(instruction: str) -> str:
    """The shallow reading of an instruction in the suite's words or in a wording of the
    paraphrase suite (docs/tasks.md; docs/suites.md: a floor reads the nouns of whatever
    wording the suite uses, so the paraphrase floor is not zero by construction)."""
    matched = match_instruction(instruction)
    if matched is None and (found := match_paraphrase(instruction)) is not None:
        matched = (get_template(found[0]), found[1])
    if matched is None:
        return lines("say('shallow: not an instruction of the suite')")
    template, attributes = matched
    write = SHALLOW_PROGRAMS.get(template.id)
    return template.program(attributes) if write is None else write(attributes)


@dataclass(frozen=True)
class RandomStrategy:
    """A random block onto a random object or named place; needs no model."""

    time_limit_s: float | None = None
    name: str = "random"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        return run_scripted(self.name, random_program(brief), api, self.time_limit_s)


@dataclass(frozen=True)
class ShallowStrategy:
    """The instruction's nouns without its relation; needs no model."""

    time_limit_s: float | None = None
    name: str = "shallow"

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        return run_scripted(self.name, shallow_program(brief.instruction), api,
                            self.time_limit_s)

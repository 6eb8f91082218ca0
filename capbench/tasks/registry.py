"""The one registry of templates, by stable id."""

from __future__ import annotations

from capbench.errors import ConfigError
from capbench.tasks.all_in_bowl import AllInBowl
from capbench.tasks.all_on_location import AllOnLocation
from capbench.tasks.base import Template, TemplateBase
from capbench.tasks.block_direction_of_bowl import BlockDirectionOfBowl
from capbench.tasks.block_distance_to_bowl import BlockDistanceToBowl
from capbench.tasks.corner_distance_to_bowl import CornerDistanceToBowl
from capbench.tasks.different_corners import DifferentCorners
from capbench.tasks.line import Line
from capbench.tasks.magnitude_direction_of_bowl import MagnitudeDirectionOfBowl
from capbench.tasks.matching_bowls import MatchingBowls
from capbench.tasks.mismatched_bowls import MismatchedBowls
from capbench.tasks.nth_block_from_direction import NthBlockFromDirection
from capbench.tasks.pick_place import PickPlace
from capbench.tasks.stack_all import StackAll
from capbench.tasks.stack_on_location import StackOnLocation
from capbench.tasks.vocab import SEEN_TEMPLATES, UNSEEN_TEMPLATES

_ALL: tuple[TemplateBase, ...] = (
    PickPlace(),
    StackAll(),
    AllOnLocation(),
    AllInBowl(),
    MatchingBowls(),
    BlockDirectionOfBowl(),
    BlockDistanceToBowl(),
    NthBlockFromDirection(),
    DifferentCorners(),
    MismatchedBowls(),
    StackOnLocation(),
    MagnitudeDirectionOfBowl(),
    CornerDistanceToBowl(),
    Line(),
)
TEMPLATES: dict[str, Template] = {t.id: t for t in _ALL}
assert tuple(TEMPLATES) == SEEN_TEMPLATES + UNSEEN_TEMPLATES, "registry and vocab disagree"


def get_template(template_id: str) -> Template:
    """The template with this id; an unknown id is a `ConfigError` listing the valid ones."""
    try:
        return TEMPLATES[template_id]
    except KeyError:
        raise ConfigError(
            f"unknown task template {template_id!r}; valid templates: {', '.join(TEMPLATES)}"
        ) from None


def match_instruction(instruction: str) -> tuple[Template, dict[str, str]] | None:
    """The template an instruction is worded after and its attributes, or None."""
    for template in TEMPLATES.values():
        attributes = template.parse(instruction)
        if attributes is not None:
            return template, attributes
    return None

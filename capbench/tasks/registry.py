"""The one registry of templates, by stable id."""

from __future__ import annotations

from capbench.core.errors import ConfigError
from capbench.tasks.base import Template, TemplateBase
from capbench.tasks.templates.all_in_bowl import AllInBowl
from capbench.tasks.templates.all_on_location import AllOnLocation
from capbench.tasks.templates.block_direction_of_bowl import BlockDirectionOfBowl
from capbench.tasks.templates.block_distance_to_bowl import BlockDistanceToBowl
from capbench.tasks.templates.corner_distance_to_bowl import CornerDistanceToBowl
from capbench.tasks.templates.different_corners import DifferentCorners
from capbench.tasks.templates.line import Line
from capbench.tasks.templates.magnitude_direction_of_bowl import MagnitudeDirectionOfBowl
from capbench.tasks.templates.matching_bowls import MatchingBowls
from capbench.tasks.templates.mismatched_bowls import MismatchedBowls
from capbench.tasks.templates.nth_block_from_direction import NthBlockFromDirection
from capbench.tasks.templates.pick_place import PickPlace
from capbench.tasks.templates.stack_all import StackAll
from capbench.tasks.templates.stack_on_location import StackOnLocation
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

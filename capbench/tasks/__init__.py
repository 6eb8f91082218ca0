"""The task suite: templates, attribute vocabularies, splits, suites and seeded episodes.

`build_episodes(suite, seed, n)` gives every strategy the same scenes, instructions and
ground truth; `get_template(id).check(episode, final_state)` judges the result.
"""

from capbench.tasks.base import CheckResult, Episode, Sample, Template
from capbench.tasks.episodes import build_episode, build_episodes, episode_seed, suite_cells
from capbench.tasks.registry import TEMPLATES, get_template, match_instruction
from capbench.tasks.vocab import (
    SPLIT_TEMPLATES,
    SPLIT_VOCAB,
    SPLITS,
    SUITE_EPISODES_PER_CELL,
    SUITES,
    Cell,
    Vocabulary,
)

__all__ = [
    "SPLITS",
    "SPLIT_TEMPLATES",
    "SPLIT_VOCAB",
    "SUITES",
    "SUITE_EPISODES_PER_CELL",
    "TEMPLATES",
    "Cell",
    "CheckResult",
    "Episode",
    "Sample",
    "Template",
    "Vocabulary",
    "build_episode",
    "build_episodes",
    "episode_seed",
    "get_template",
    "match_instruction",
    "suite_cells",
]

"""The product names the multi-agent paper by its title, never as a "seed" paper.

A random seed stays a seed: only phrases that use the word for the paper are refused.
Docs give the full title before they first say "the multi-agent paper".
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TITLE = "Improving LLM code generated policies using Multi-Agent Reasoning Frameworks"
ROOTS = ("capbench", "configs", "prompts", "docs", "tests", "fixtures")
TOP_FILES = ("README.md", "pyproject.toml", "setup.py", ".ci/run")
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".txt", ".csv", ".html", ".jsonl", ".toml", ""}
PAPER_WORDS = (r"papers?|article|authors?|work|study|method|chain|fig(?:ure|\.)?|"
               r"tables?|appendix|text|prompts?|agents?")
SEED_PAPER = re.compile(
    # "seed paper", "SEED_PAPER", "the seed's chain", "seed-paper"; and the paper's folder.
    rf"(?<![a-z])seed(?:'s)?[\s_-]+(?:{PAPER_WORDS})(?![a-z])|(?<![a-z])seed/",
    re.IGNORECASE,
)


def _files() -> list[Path]:
    found = [REPO / name for name in TOP_FILES if (REPO / name).is_file()]
    for root in ROOTS:
        found += [p for p in (REPO / root).rglob("*") if p.is_file()
                  and p.suffix in SUFFIXES and "__pycache__" not in p.parts]
    return [p for p in found if p != Path(__file__).resolve()]


@pytest.mark.parametrize("text", [
    "in the layout of seed paper Fig. 2", "the Seed Paper's chain", "seed-paper numbers",
    "SEED_PAPER_TITLE", "as in the seed's appendix", "the seed's agents", "see seed/paper.md",
])
def test_the_pattern_catches_the_paper_called_seed(text: str) -> None:
    assert SEED_PAPER.search(text)


@pytest.mark.parametrize("text", [
    "a random seed", "the seed ignores it", "Suite seed: the same seed, the same episodes.",
    "seed 0", "--seed", "tasks.seed=1", "the seed of the first random scene", "seeds flow",
    "episode seed derived from the suite seed and the cell", "*name* is not part of the seed,",
    "seed=seed + i", "seeded determinism", "rng_seed",
])
def test_a_random_seed_stays_a_seed(text: str) -> None:
    assert not SEED_PAPER.search(text)


def test_nothing_calls_the_multi_agent_paper_a_seed() -> None:
    hits = []
    for path in _files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for match in SEED_PAPER.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            hits.append(f"{path.relative_to(REPO)}:{line}: {match.group(0)!r}")
    assert not hits, "call it by its title, then 'the multi-agent paper':\n" + "\n".join(hits)


def test_docs_give_the_title_before_the_short_name() -> None:
    docs = [REPO / "README.md", REPO / "prompts" / "README.md",
            *sorted((REPO / "docs").glob("*.md"))]
    for path in docs:
        text = " ".join(path.read_text(encoding="utf-8").replace("*", "").split())
        short = text.lower().find("the multi-agent paper")
        if short >= 0:
            title = text.find(TITLE)
            assert 0 <= title < short, f"{path.name}: give the title before 'the multi-agent paper'"

"""Which cells the prompts in use give away: unseen-split words in what a model is shown.

Unseen cells test generalisation only while no prompt shows their words. A user's own
`prompt_dir`, or CaP's published prompts (pink, cyan, "bottom side", "farthest", ...),
quietly make them seen. `scan` reads the prompt folder as text (every `*.txt` in it,
since `@include` can reach any file) plus any tool descriptions, and names each
unseen-split word with its file and line, and the cells it affects. It never fails a
run: `capbench validate` and `capbench run` print the hits, the manifest keeps them, and
the report marks the cells.

Words match as whole lowercase letter runs, so identifiers count (`get_pt_to_the_bottom`
holds "bottom"), and a phrase ("a lot", "bottom side") must appear on one line. An
unseen word inside a seen phrase ("right" in "top right corner") is not a hit.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import BaseModel, Field

from capbench.tasks import SPLIT_VOCAB, TEMPLATES, Cell, Vocabulary, suite_cells
from capbench.tasks.vocab import SEEN_VOCAB

if TYPE_CHECKING:
    from capbench.config import RunConfig

# Vocabulary field -> the template slot kinds that use it; colours are in every scene.
FIELD_SLOTS: dict[str, frozenset[str] | None] = {
    "colors": None, "places": frozenset({"place"}), "directions": frozenset({"direction"}),
    "distances": frozenset({"distance"}), "magnitudes": frozenset({"magnitude"}),
    "nths": frozenset({"nth"}), "lines": frozenset({"line"}),
}
# Other spellings a prompt may use for a vocabulary word.
SPELLINGS: dict[str, tuple[str, ...]] = {"gray": ("grey",)}


class ContaminationHit(BaseModel):
    """One unseen-split word in a text a model sees."""

    file: str = Field(description="The prompt file, or 'tool:<name>' for a tool description.")
    line: int = Field(description="1-based line number.")
    word: str = Field(description="The vocabulary value found, e.g. 'pink' or 'bottom side'.")
    attribute: str = Field(description="Its vocabulary field, e.g. 'colors' or 'places'.")


class Contamination(BaseModel):
    """The scan of one run's prompts, as kept in the manifest."""

    prompt_dir: str | None = Field(description="The prompt folder scanned.")
    scanned: int = Field(description="How many texts (files and tool descriptions) were read.")
    hits: list[ContaminationHit] = Field(default_factory=list)
    cells: list[str] = Field(default_factory=list,
                             description="Contaminated cells, as '<split>/<template>'.")

    def lines(self, limit: int = 20) -> list[str]:
        """The hits as `file:line: 'word' (attribute)`, capped, for a terminal."""
        shown = [f"{h.file}:{h.line}: {h.word!r} ({h.attribute})" for h in self.hits[:limit]]
        if len(self.hits) > limit:
            shown.append(f"... and {len(self.hits) - limit} more")
        return shown


@dataclass(frozen=True)
class _Word:
    value: str
    attribute: str
    tokens: tuple[str, ...]


def _tokens(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def _unseen_words(vocab: Vocabulary) -> list[_Word]:
    """Every value of `vocab` that the seen vocabulary does not have, with its spellings."""
    words = []
    for f in fields(Vocabulary):
        seen = set(getattr(SEEN_VOCAB, f.name))
        for value in getattr(vocab, f.name):
            if value not in seen:
                for spelling in (value, *SPELLINGS.get(value, ())):
                    words.append(_Word(value, f.name, tuple(_tokens(spelling))))
    return words


def _seen_phrases() -> list[tuple[str, ...]]:
    """Seen values of two or more words, also without a trailing corner/side ("top right")."""
    phrases = set()
    for f in fields(Vocabulary):
        for value in getattr(SEEN_VOCAB, f.name):
            tokens = tuple(_tokens(value))
            if len(tokens) > 1:
                phrases.add(tokens)
                if tokens[-1] in ("corner", "side") and len(tokens) > 2:
                    phrases.add(tokens[:-1])
    return sorted(phrases)


def _find(tokens: Sequence[str], phrase: Sequence[str]) -> list[int]:
    n = len(phrase)
    return [i for i in range(len(tokens) - n + 1) if tuple(tokens[i:i + n]) == tuple(phrase)]


def _line_hits(text: str, words: Sequence[_Word]) -> Iterable[tuple[int, _Word]]:
    masks = _seen_phrases()
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = _tokens(line)
        masked = {i for phrase in masks for start in _find(tokens, phrase)
                  for i in range(start, start + len(phrase))}
        for word in words:
            for start in _find(tokens, word.tokens):
                if not set(range(start, start + len(word.tokens))) <= masked:
                    yield number, word
                    break


def _affected(cells: Sequence[Cell], word: _Word) -> list[Cell]:
    slots = FIELD_SLOTS[word.attribute]
    affected = []
    for cell in cells:
        if word.value not in getattr(SPLIT_VOCAB[cell.split], word.attribute):
            continue
        template_slots = set(getattr(TEMPLATES[cell.template], "slots", {}).values())
        if slots is None or template_slots & slots:
            affected.append(cell)
    return affected


def scan(prompt_dir: Path | None, tools: Mapping[str, str], cells: Sequence[Cell]) -> Contamination:
    """Scan every `*.txt` under `prompt_dir` and each tool description for the unseen words
    of `cells`' vocabularies; the result names the hits and the cells they affect."""
    words: dict[tuple[str, str, tuple[str, ...]], _Word] = {}
    for cell in cells:
        for word in _unseen_words(SPLIT_VOCAB[cell.split]):
            words[(word.value, word.attribute, word.tokens)] = word
    texts: list[tuple[str, str]] = []
    if prompt_dir is not None:
        texts += [(str(path), path.read_text(encoding="utf-8", errors="replace"))
                  for path in sorted(prompt_dir.rglob("*.txt"))]
    texts += [(f"tool:{name}", text) for name, text in sorted(tools.items())]
    hits, contaminated = [], set()
    for source, text in texts:
        for number, word in _line_hits(text, list(words.values())):
            hits.append(ContaminationHit(file=source, line=number, word=word.value,
                                         attribute=word.attribute))
            contaminated |= {f"{c.split}/{c.template}" for c in _affected(cells, word)}
    order = [f"{c.split}/{c.template}" for c in cells]
    return Contamination(prompt_dir=None if prompt_dir is None else str(prompt_dir),
                         scanned=len(texts), hits=hits,
                         cells=[key for key in order if key in contaminated])


def scan_config(config: RunConfig) -> Contamination | None:
    """The scan of what `config`'s strategy shows its model; None for the oracle (no model).

    Only this function reaches into policy/, for the prompt folder in use and the
    multi-agent chain's tool descriptions.
    """
    from capbench.policy.registry import ModelOptions, validate_options

    options = validate_options(config.strategy.name, config.strategy.options)
    if not isinstance(options, ModelOptions):
        return None
    from capbench.policy.lmp import prompt_dir_or_default

    tools: dict[str, str] = {}
    if config.strategy.name == "multi_agent":
        import json

        from capbench.policy.multi_agent import TOOLS

        tools = {name: f"{text}\n{json.dumps(params)}" for name, (text, params) in TOOLS.items()}
    tasks = config.tasks
    cells = (suite_cells(tasks.suite) if tasks.cells is None
             else [Cell(c.split, c.template) for c in tasks.cells])
    return scan(prompt_dir_or_default(options.prompt_dir), tools, cells)

"""Which episodes the prompts in use give away: the unseen words of their own instructions.

Unseen cells test generalisation only while no prompt shows their words. A user's own
`prompt_dir`, or CaP's published prompts (pink, cyan, "bottom side", "farthest", ...),
quietly make them seen. `scan` reads the prompt folder as text (every `*.txt` in it,
since `@include` can reach any file) plus any tool descriptions, and names each
unseen-split word with its file and line. An episode is flagged when the prompts show an
unseen word of its own instruction: a prompt that says "pink" flags the episodes that ask
for something pink, not every episode of a split whose vocabulary has pink; one that says
"fourth" flags the nth episodes that ask for the fourth. A cell is contaminated when any
of its episodes is. It never fails a run: `capbench validate` and `capbench run` print the
hits, the manifest keeps them with the flagged episodes, and the report counts and marks
them.

Words match as whole lowercase letter runs, so identifiers count (`get_pt_to_the_bottom`
holds "bottom"), and a phrase ("a lot", "bottom side") must appear on one line. An
unseen word inside a seen phrase ("right" in "top right corner") is not a hit, in a
prompt or in an instruction.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from capbench.results.rundir import Contamination, ContaminationHit
from capbench.tasks import SPLIT_VOCAB, Cell, Vocabulary, suite_cells
from capbench.tasks.base import frame_regex
from capbench.tasks.paraphrase import frame_for
from capbench.tasks.suites import PERTURBATIONS
from capbench.tasks.vocab import SEEN_VOCAB

if TYPE_CHECKING:
    from capbench.run.config import RunConfig
    from capbench.tasks.base import Episode

# The attribute of a hit that is a paraphrase suite's wording, not a vocabulary word.
PARAPHRASE_ATTRIBUTE = "paraphrase"
PARAPHRASE_SUITES = frozenset(name for name, change in PERTURBATIONS.items() if change.paraphrase)
# Other spellings a prompt may use for a vocabulary word.
SPELLINGS: dict[str, tuple[str, ...]] = {"gray": ("grey",)}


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


@functools.cache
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


def _instruction_words(instruction: str, words: Sequence[_Word]) -> set[str]:
    """The unseen vocabulary values an instruction asks for: each found outside seen
    phrases and not inside a longer value found ("right" in "bottom right corner" is the
    place, not the direction)."""
    tokens = _tokens(instruction)
    spans = [(start, start + len(w.tokens), w.value) for _, w in _line_hits(instruction, words)
             for start in _find(tokens, w.tokens)]
    return {value for start, end, value in spans
            if not any(s <= start and end <= e and (e - s) > (end - start)
                       for s, e, _ in spans)}


def flagged_episodes(episodes: Iterable[Episode], shown: set[str]) -> dict[str, list[str]]:
    """Each episode whose own instruction holds an unseen word of its split that the
    prompts show (`shown`), with those words."""
    words_of = {split: _unseen_words(vocab) for split, vocab in SPLIT_VOCAB.items()}
    found: dict[tuple[str, str], set[str]] = {}  # instructions repeat across episodes
    flagged = {}
    for episode in episodes:
        key = (episode.split, episode.instruction)
        if key not in found:
            found[key] = _instruction_words(episode.instruction, words_of[episode.split])
        words = found[key] & shown
        if words:
            flagged[episode.id] = sorted(words)
    return flagged


def paraphrase_hits(texts: Sequence[tuple[str, str]],
                    frames: Iterable[str]) -> list[ContaminationHit]:
    """Each line of `texts` that is an instance of a paraphrase wording (any slot values):
    a prompt that shows it makes the paraphrase suite's episodes in it seen."""
    patterns = [(frame, re.compile(frame_regex(frame), re.IGNORECASE)) for frame in sorted(frames)]
    return [ContaminationHit(file=source, line=number, word=frame,
                             attribute=PARAPHRASE_ATTRIBUTE)
            for source, text in texts
            for number, line in enumerate(text.splitlines(), start=1)
            for frame, pattern in patterns if pattern.search(line)]


def scan(prompt_dir: Path | None, tools: Mapping[str, str], splits: Iterable[str],
         episodes: Sequence[Episode] | None = None) -> Contamination:
    """Scan every `*.txt` under `prompt_dir` and each tool description for the unseen words
    of `splits`' vocabularies; with `episodes`, also flag those whose own instruction holds
    a word found, and their cells (without, `episodes` stays None: not checked)."""
    words: dict[tuple[str, str, tuple[str, ...]], _Word] = {}
    for split in dict.fromkeys(splits):
        for word in _unseen_words(SPLIT_VOCAB[split]):
            words[(word.value, word.attribute, word.tokens)] = word
    texts: list[tuple[str, str]] = []
    if prompt_dir is not None:
        texts += [(str(path), path.read_text(encoding="utf-8", errors="replace"))
                  for path in sorted(prompt_dir.rglob("*.txt"))]
    texts += [(f"tool:{name}", text) for name, text in sorted(tools.items())]
    hits = [ContaminationHit(file=source, line=number, word=word.value,
                             attribute=word.attribute)
            for source, text in texts for number, word in _line_hits(text, list(words.values()))]
    paraphrased = [e for e in episodes or () if e.suite in PARAPHRASE_SUITES]
    if paraphrased:
        hits += paraphrase_hits(texts, {frame_for(e.template, e.seed) for e in paraphrased})
    found = Contamination(prompt_dir=None if prompt_dir is None else str(prompt_dir),
                          scanned=len(texts), hits=hits)
    if episodes is None:
        return found
    flagged = flagged_episodes(episodes, {hit.word for hit in hits})
    shown = {hit.word for hit in hits if hit.attribute == PARAPHRASE_ATTRIBUTE}
    for e in paraphrased:
        if (frame := frame_for(e.template, e.seed)) in shown:
            flagged[e.id] = sorted({*flagged.get(e.id, []), frame})
    marked = {f"{e.split}/{e.template}" for e in episodes if e.id in flagged}
    order = dict.fromkeys(f"{e.split}/{e.template}" for e in episodes)  # the suite's order
    return found.model_copy(update={"cells": [c for c in order if c in marked], "episodes": flagged,
                                    "checked": len(episodes)})


def scan_config(config: RunConfig, episodes: Sequence[Episode] | None = None
                ) -> Contamination | None:
    """The scan of what `config`'s strategy shows its model, flagging `episodes` when given
    (the run's plan: sampling it is the runner's cost); None for the oracle (no model).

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

        from capbench.policy.strategies.multi_agent import TOOLS

        tools = {name: f"{text}\n{json.dumps(params)}" for name, (text, params) in TOOLS.items()}
    tasks = config.tasks
    cells = (suite_cells(tasks.suite) if tasks.cells is None
             else [Cell(c.split, c.template) for c in tasks.cells])
    return scan(prompt_dir_or_default(options.prompt_dir), tools,
                [cell.split for cell in cells], episodes)

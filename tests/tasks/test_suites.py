"""The robustness suites (docs/suites.md): table6's episodes, each changed in one way.

A referee's questions, each a test: does a suite episode pair with its table6 episode; does
a paraphrase mean what its template means, and leak none of its words or of the prompts';
does the checker see the clutter; is the change deterministic.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from capbench.core.data import data_dir
from capbench.run.contamination import (
    _instruction_words,
    _unseen_words,
    paraphrase_hits,
    scan,
)
from capbench.sim.env import validate_scene
from capbench.tasks import (
    SPLIT_VOCAB,
    SUITES,
    TEMPLATES,
    Cell,
    build_episode,
    build_episodes,
    get_template,
    match_instruction,
)
from capbench.tasks.base import Episode
from capbench.tasks.paraphrase import PARAPHRASES, frame_for, literal_words, match_paraphrase
from capbench.tasks.suites import CLUTTER_OBJECTS, PERTURBATIONS, noise_sigma
from capbench.tasks.vocab import ROBUSTNESS_SUITES, SPLIT_TEMPLATES
from tests.tasks.helpers import KinematicAPI, run_kinematic

PER_CELL = 3


@pytest.fixture(scope="module")
def standard() -> dict[str, Episode]:
    return {e.id: e for e in build_episodes("table6", 0, PER_CELL)}


@pytest.fixture(scope="module")
def suites() -> dict[str, list[Episode]]:
    return {suite: build_episodes(suite, 0, PER_CELL) for suite in ROBUSTNESS_SUITES}


def _added(episode: Episode, base: Episode) -> list[str]:
    before = set(base.scene.names())
    return [name for name in episode.scene.names() if name not in before]


def test_every_suite_has_table6s_cells_and_episode_identities(standard, suites) -> None:
    for suite, episodes in suites.items():
        assert SUITES[suite] == SUITES["table6"]
        assert [e.id for e in episodes] == list(standard)
        for e in episodes:
            base = standard[e.id]
            assert (e.suite, e.split, e.template, e.index, e.seed, dict(e.attributes)) == (
                suite, base.split, base.template, base.index, base.seed, dict(base.attributes))


def test_each_suite_changes_only_its_own_thing(standard, suites) -> None:
    for e in suites["paraphrase"]:
        base = standard[e.id]
        assert e.instruction != base.instruction
        assert (e.scene, e.goal, e.perception_noise_m) == (base.scene, base.goal, 0.0)
    for e in suites["clutter"]:
        base = standard[e.id]
        assert (e.instruction, e.perception_noise_m) == (base.instruction, 0.0)
        kept = [o for o in e.scene.objects if o.name in base.scene.names()]
        assert sorted(kept, key=lambda o: o.name) == sorted(base.scene.objects,
                                                            key=lambda o: o.name)
    for suite in ("noise_5mm", "noise_10mm", "noise_20mm"):
        for e in suites[suite]:
            assert dataclasses.replace(e, suite="table6", perception_noise_m=0.0) == \
                dataclasses.replace(standard[e.id], suite="table6")
            assert e.perception_noise_m == noise_sigma(suite) == PERTURBATIONS[
                suite].noise_sigma_m > 0


def test_suite_episodes_are_deterministic(suites) -> None:
    for suite in ("paraphrase", "clutter"):
        again = build_episodes(suite, 0, PER_CELL)
        assert again == suites[suite]


# --- paraphrase ------------------------------------------------------------------------

def test_every_template_has_several_wordings_with_its_own_slots() -> None:
    assert set(PARAPHRASES) == set(TEMPLATES)
    for template_id, frames in PARAPHRASES.items():
        slots = set(get_template(template_id).slots)
        assert len(frames) >= 3 and len(set(frames)) == len(frames)
        for frame in frames:
            assert set(re.findall(r"\{(\w+)\}", frame)) == slots, frame


def test_episodes_draw_every_wording() -> None:
    for template_id, frames in PARAPHRASES.items():
        drawn = {frame_for(template_id, seed) for seed in range(200)}
        assert drawn == set(frames), template_id


def _with_frame(base: Episode, frame: str) -> Episode:
    return dataclasses.replace(base, suite="paraphrase",
                               instruction=frame.format(**base.attributes))


def test_each_wording_means_what_its_template_means(standard) -> None:
    """The oracle, given the original instruction, passes every paraphrased episode's
    checker; the paraphrase reads back to the same attributes; a lazy policy fails it."""
    for base in standard.values():
        template = get_template(base.template)
        original = template.parse(base.instruction)
        assert original == dict(base.attributes)
        for frame in PARAPHRASES[base.template]:
            episode = _with_frame(base, frame)
            assert match_paraphrase(episode.instruction) == (base.template, original)
            assert run_kinematic(episode, template.program(original)), (episode.id, frame)
            assert not run_kinematic(episode, "say('done')\n"), (episode.id, frame)


def test_no_wording_leaks_a_templates_words() -> None:
    """No paraphrase is readable with a template's own pattern, and none shares a run of
    three words with any template's text (slots aside)."""
    def triples(text: str) -> set[tuple[str, ...]]:
        return {tuple(run[i:i + 3]) for run in literal_words(text) for i in range(len(run) - 2)}

    template_triples = set().union(*(triples(t.text) for t in TEMPLATES.values()))
    for template_id, frames in PARAPHRASES.items():
        for frame in frames:
            assert not triples(frame) & template_triples, frame
            for e in build_episodes("paraphrase", 0, 2, [c for c in SUITES["table6"]
                                                          if c.template == template_id]):
                assert match_instruction(e.instruction) is None, e.instruction


def test_no_prompt_shows_a_wording() -> None:
    """Held out: no line of any shipped prompt is an instance of any paraphrase, and no
    prompt holds four consecutive words of one."""
    texts = [(str(p), p.read_text(encoding="utf-8"))
             for p in sorted(data_dir("prompts").rglob("*.txt"))]
    assert texts
    frames = [f for fs in PARAPHRASES.values() for f in fs]
    assert paraphrase_hits(texts, frames) == []
    prompt_runs = " ".join(" ".join(re.findall(r"[a-z]+", t.lower())) for _, t in texts)
    for frame in frames:
        for run in literal_words(frame):
            for i in range(len(run) - 3):
                assert f" {' '.join(run[i:i + 4])} " not in f" {prompt_runs} ", (frame, run)


def test_a_paraphrase_asks_for_exactly_the_vocabulary_of_its_original(standard, suites) -> None:
    """The contamination scan reads a paraphrase as it reads its original: its frames
    add no vocabulary word (no "right" or "bottom" outside a slot)."""
    for e in suites["paraphrase"]:
        words = _unseen_words(SPLIT_VOCAB[e.split])
        assert _instruction_words(e.instruction, words) == _instruction_words(
            standard[e.id].instruction, words), e.instruction
    for frames in PARAPHRASES.values():
        for frame in frames:
            bare = " ".join(w for run in literal_words(frame) for w in run)
            assert not _instruction_words(bare, _unseen_words(SPLIT_VOCAB[
                "unseen_attributes_unseen_instructions"])), frame


def test_the_scan_flags_a_paraphrase_only_when_a_prompt_shows_it(tmp_path: Path,
                                                                 suites) -> None:
    episodes = suites["paraphrase"]
    prompts = data_dir("prompts")
    clean = scan(prompts, {}, [e.split for e in episodes], episodes)
    table6 = build_episodes("table6", 0, PER_CELL)
    assert clean.episodes == scan(prompts, {}, [e.split for e in table6], table6).episodes
    shown = episodes[0]
    (tmp_path / "leak.txt").write_text(f"objects = ['x']\n# {shown.instruction}.\nsay('ok')\n",
                                       encoding="utf-8")
    leaked = scan(tmp_path, {}, [e.split for e in episodes], episodes)
    frame = frame_for(shown.template, shown.seed)
    assert frame in leaked.episodes[shown.id]
    same_frame = {e.id for e in episodes if frame_for(e.template, e.seed) == frame}
    assert {i for i, words in leaked.episodes.items() if frame in words} == same_frame
    # Without the paraphrase layer (the same prompts, table6's wording) nothing is flagged.
    assert not scan(tmp_path, {}, [e.split for e in table6], table6).episodes


def test_the_shallow_floor_reads_a_paraphrase_as_its_original(standard, suites) -> None:
    from capbench.policy.strategies.baselines import shallow_program

    for e in suites["paraphrase"]:
        assert shallow_program(e.instruction) == shallow_program(standard[e.id].instruction)


# --- clutter ---------------------------------------------------------------------------

ALL_BLOCK_TEMPLATES = {"stack_all", "all_on_location", "all_in_bowl", "different_corners",
                       "stack_on_location", "line", "mismatched_bowls", "matching_bowls"}


def test_clutter_adds_new_objects_the_instruction_does_not_ask_to_move(standard,
                                                                       suites) -> None:
    counts = []
    for e in suites["clutter"]:
        base = standard[e.id]
        added = _added(e, base)
        counts.append(len(added))
        validate_scene(e.scene)
        template = get_template(e.template)
        assert template.movers(e.goal) == template.movers(base.goal)
        assert not set(added) & set(template.movers(e.goal))
        if e.template in ALL_BLOCK_TEMPLATES:
            # "all the blocks" would take in a clutter block: none is added there
            assert all(name.endswith("bowl") for name in added), (e.id, added)
    assert max(counts) == CLUTTER_OBJECTS
    assert sum(c == CLUTTER_OBJECTS for c in counts) >= 0.9 * len(counts)


def test_clutter_is_not_told_apart_by_the_object_lists_order(standard, suites) -> None:
    """Clutter is spread among the objects of its kind, not appended after them."""
    places = [e.scene.names().index(name) for e in suites["clutter"]
              for name in _added(e, standard[e.id])]
    kinds_last = [e.scene.names().index(name) == len(e.scene.names("block")) - 1
                  for e in suites["clutter"] for name in _added(e, standard[e.id])
                  if name.endswith("block")]
    assert len(set(places)) > 3
    assert not all(kinds_last)


def _cluttered_with_block(suites, standard) -> Episode:
    return next(e for e in suites["clutter"] if e.template == "pick_place"
                and any(n.endswith("block") for n in _added(e, standard[e.id])))


def test_the_oracle_passes_clutter_and_moving_a_clutter_block_fails(standard, suites) -> None:
    for e in suites["clutter"]:
        template = get_template(e.template)
        assert run_kinematic(e, template.program(e.attributes)), e.id
    episode = _cluttered_with_block(suites, standard)
    clutter = next(n for n in _added(episode, standard[episode.id]) if n.endswith("block"))
    template = get_template(episode.template)
    sloppy = template.program(episode.attributes) + \
        f"put_first_on_second('{clutter}', denormalize_xy([0.5, 0.5]))\n"
    api = KinematicAPI(episode.scene)
    from capbench.isolation.check import execute

    assert execute(sloppy, api.namespace()).status == "completed"
    result = template.check(episode, api.state())
    assert result.lenient and not result.success
    assert result.disturbed == (clutter,) and result.kind == "collateral"


def test_clutter_keeps_clear_of_the_movers_and_the_named_places(standard, suites) -> None:
    from capbench.core.scene import SPAWN_MIN_SEPARATION
    from capbench.tasks import tolerances as tol
    from capbench.tasks.vocab import PLACE_POSITIONS

    for e in suites["clutter"]:
        base = standard[e.id]
        movers = get_template(e.template).movers(e.goal)
        at = {o.name: np.array([o.x, o.y]) for o in e.scene.objects}
        for name in _added(e, base):
            for mover in movers:
                assert np.linalg.norm(at[name] - at[mover]) >= SPAWN_MIN_SEPARATION
            for point in PLACE_POSITIONS.values():
                assert np.linalg.norm(at[name] - np.array(point)) >= tol.TARGET_CLEARANCE


@pytest.mark.parametrize("suite", ROBUSTNESS_SUITES)
def test_a_suite_builds_one_cell_alone_as_in_the_whole_suite(suite, suites) -> None:
    cell = Cell("unseen_attributes_unseen_instructions", SPLIT_TEMPLATES[
        "unseen_attributes_unseen_instructions"][0])
    alone = build_episode(suite, 0, cell, 1)
    assert alone in suites[suite]


def test_the_scripted_stand_in_knows_no_paraphrase(suites) -> None:
    """docs/suites.md says the stand-in fails every paraphrase: it reads no wording of them."""
    from capbench.standin.programs import match_wording

    assert all(match_wording(e.instruction) is None for e in suites["paraphrase"])


def test_clutter_rebuilds_each_episodes_own_layout(standard) -> None:
    """The clutter suite re-resolves a template on its own layout, drawn again from the
    episode seed: that layout must be the episode's (same words, same colours)."""
    for e in standard.values():
        layout = get_template(e.template).layout(np.random.default_rng(e.seed),
                                                 SPLIT_VOCAB[e.split])
        assert dict(layout.attributes) == dict(e.attributes)
        assert sorted(layout.blocks) == sorted(o.color for o in e.scene.objects
                                               if o.kind == "block")
        assert sorted(layout.bowls) == sorted(o.color for o in e.scene.objects
                                              if o.kind == "bowl")

"""A real small model's recorded answers, fed through answer parsing, the sandbox, the
simulator and the checker. They are messy in ways nobody here wrote, and keyed by episode,
caller and ordinal rather than by prompt, so a prompt edit keeps them usable.

qwen_cot and qwen_cap_script were recorded on suite version 2 and physics version 2
(capbench/core/versions.py), the current ones. qwen_cap_turns and qwen_multi_agent are still
the answers recorded on suite version 1 and physics version 1: EXPECTED is what they give
replayed on the current scenes, which differ, so an answer may name an object its new
scene lacks (UnknownObjectError). docs/cassettes.md says how to re-record them."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pytest

from capbench.llm.base import EpisodeLLM, ModelSettings
from capbench.policy.base import Brief
from capbench.policy.registry import build_strategy
from capbench.standin.recorded import RecordedAnswer, RecordedAnswers, load_answers

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "real_answers"
MODEL = "qwen2.5-coder-0.5b-instruct"
FILES = sorted((FIXTURES / MODEL).glob("*.jsonl"))

# file stem -> short episode id -> outcome: the checker's verdict for code that ran to its end
# ("success" or "failure"), else the strategy's status (with the error's type for a code
# error).
EXPECTED: dict[str, dict[str, str]] = {
    "qwen_cap_script": {
        "SS/block_direction_of_bowl/0": "code_error: NameError",
        "SS/block_direction_of_bowl/1": "code_error: UnknownObjectError",
        "US/block_direction_of_bowl/0": "code_error: UnknownObjectError",
        "US/block_direction_of_bowl/1": "failure",
        "US/nth_block_from_direction/0": "code_error: UnknownObjectError",
        "US/nth_block_from_direction/1": "code_error: UnknownObjectError",
        "UU/corner_distance_to_bowl/0": "failure",
        "UU/corner_distance_to_bowl/1": "failure",
        "UU/magnitude_direction_of_bowl/0": "failure",
        "UU/magnitude_direction_of_bowl/1": "failure",
        "UU/mismatched_bowls/0": "code_error: NameError",
        "UU/mismatched_bowls/1": "code_error: NameError",
    },
    "qwen_cap_turns": {
        "SS/block_direction_of_bowl/0": "code_error: LMPFailure",
        "US/block_direction_of_bowl/0": "code_error: LMPFailure",
        "US/nth_block_from_direction/0": "failure",
        "UU/corner_distance_to_bowl/0": "code_error: UnknownObjectError",
        "UU/magnitude_direction_of_bowl/0": "code_error: LMPFailure",
        "UU/mismatched_bowls/0": "failure",
    },
    "qwen_cot": {
        "SS/block_direction_of_bowl/0": "code_error: SyntaxError",
        "SS/block_direction_of_bowl/1": "code_error: NameError",
        "US/block_direction_of_bowl/0": "code_error: SyntaxError",
        "US/block_direction_of_bowl/1": "code_error: SyntaxError",
        "US/nth_block_from_direction/0": "code_error: NameError",
        "US/nth_block_from_direction/1": "code_error: SyntaxError",
        "UU/corner_distance_to_bowl/0": "code_error: SyntaxError",
        "UU/corner_distance_to_bowl/1": "code_error: SyntaxError",
        "UU/magnitude_direction_of_bowl/0": "code_error: SyntaxError",
        "UU/magnitude_direction_of_bowl/1": "code_error: SyntaxError",
        "UU/mismatched_bowls/0": "failure",
        "UU/mismatched_bowls/1": "code_error: SyntaxError",
    },
    "qwen_multi_agent": {
        "SS/block_direction_of_bowl/0": "failure",
        "US/nth_block_from_direction/0": "failure",
        "UU/magnitude_direction_of_bowl/0": "failure",
    },
}

SPLITS = {"seen_attributes_seen_instructions": "SS", "unseen_attributes_seen_instructions": "US",
          "unseen_attributes_unseen_instructions": "UU"}


def short(episode_id: str) -> str:
    """'SS/block_direction_of_bowl/0' for an episode id: splits by their initials."""
    split, rest = episode_id.split("/", 1)
    return f"{SPLITS[split]}/{rest}"


def by_episode(answers: list[RecordedAnswer]) -> dict[str, list[RecordedAnswer]]:
    grouped: dict[str, list[RecordedAnswer]] = defaultdict(list)
    for answer in answers:
        grouped[answer.episode_id].append(answer)
    return dict(grouped)


def outcomes(answers: list[RecordedAnswer]) -> dict[str, str]:
    """Episode id -> outcome of replaying `answers` (one run's) on the simulator."""
    from capbench.policy.api import RobotAPI
    from capbench.sim import TabletopEnv
    from capbench.tasks import Cell, build_episode, get_template

    first = answers[0]
    strategy = build_strategy(first.strategy, first.options, ModelSettings(model=first.model))
    backend = RecordedAnswers(answers)
    env = TabletopEnv()
    found = {}
    try:
        for episode_id in by_episode(answers):
            split, template, index = episode_id.split("/")
            episode = build_episode(first.suite, first.seed, Cell(split, template), int(index))
            env.reset(episode.scene)
            result = strategy.run(Brief.of(episode), RobotAPI(env), EpisodeLLM(backend, episode.id))
            outcome = result.status
            if outcome == "completed":
                check = get_template(template).check(episode, env.state())
                outcome = "success" if check.success else "failure"
            elif outcome == "code_error":
                outcome += f": {(result.error or '').split(':')[0]}"
            found[short(episode_id)] = outcome
    finally:
        env.close()
    return found


def test_the_fixtures_are_labelled_and_cover_every_strategy_on_fig2():
    from capbench.tasks import SUITES

    assert {f.stem for f in FILES} == {"qwen_cap_script", "qwen_cap_turns", "qwen_cot",
                                       "qwen_multi_agent"}
    fig2 = {f"{c.split}/{c.template}" for c in SUITES["fig2"]}
    for path in FILES:
        answers = load_answers(path)
        assert {a.model for a in answers} == {f"openai/{MODEL}"}
        assert len({(a.strategy, str(a.options)) for a in answers}) == 1, path
        assert {a.episode_id.rsplit("/", 1)[0] for a in answers} <= fig2, path
        assert {(a.suite, a.seed) for a in answers} == {("fig2", 0)}


def test_the_answers_are_messy_as_real_ones_are():
    """What the parsing must survive, present in the fixtures themselves."""
    answers = {f.stem: load_answers(f) for f in FILES}
    script = [a.content or "" for a in answers["qwen_cap_script"] if a.caller == "tabletop_ui"]
    assert any(text.removeprefix("```python\n").startswith("objects = [") for text in script)
    chain = answers["qwen_multi_agent"]
    assert any(a.caller == "UI" and not a.tool_calls for a in chain)  # text, no handoff
    assert any("```" in (a.content or "") for a in answers["qwen_cot"])


@pytest.mark.slow
@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_recorded_answers_replay_to_their_outcomes(path: Path):
    found = outcomes(load_answers(path))
    assert found == EXPECTED[path.stem], f"new outcomes of {path.stem}: {found}"


def test_a_call_that_was_not_recorded_is_a_miss_that_says_what_was():
    from capbench.core.errors import ReplayMissError
    from capbench.llm.base import CallKey, LLMRequest

    answers = load_answers(FILES[0])
    backend = RecordedAnswers(answers)
    episode = answers[0].episode_id
    request = LLMRequest(model="m", messages=[{"role": "system", "content": "Role: cap/nobody\n"}])
    with pytest.raises(ReplayMissError, match=f"call 0 of nobody in episode {episode}; "
                                              "recorded there: {"):
        backend.complete(request, CallKey(episode, 0))


def test_answers_are_found_by_caller_and_ordinal_whatever_the_order_of_calls():
    """A prompt edit may change which LMP is asked first; each caller still gets its own
    answers in its own order."""
    from capbench.llm.base import CallKey, LLMRequest

    def recorded(caller: str, ordinal: int) -> RecordedAnswer:
        return RecordedAnswer(model="m", strategy="cap", options={}, suite="fig2", seed=0,
                              episode_id="e/t/0", caller=caller, ordinal=ordinal,
                              content=f"{caller} {ordinal}")

    backend = RecordedAnswers([recorded("tabletop_ui", 0), recorded("fgen", 0),
                               recorded("fgen", 1)])

    def ask(caller: str, ordinal: int) -> str | None:
        request = LLMRequest(model="m", messages=[
            {"role": "system", "content": f"Role: cap/{caller}\nYou are..."}])
        return backend.complete(request, CallKey("e/t/0", ordinal)).content

    assert [ask("fgen", 0), ask("tabletop_ui", 1), ask("fgen", 2)] == [
        "fgen 0", "tabletop_ui 0", "fgen 1"]
    assert ask("fgen", 0) == "fgen 0"  # ordinal 0 starts the episode again

"""Who is blamed for a provider's refusal: capbench for the episode's first prompt, the
policy for any later request, which carries model output."""

from __future__ import annotations

import pytest

from capbench.core.errors import LLMRequestRefused, PolicyFailure
from capbench.llm.base import LLMRequest, ModelSettings
from capbench.policy.registry import build_strategy


def refuse(request: LLMRequest) -> str:
    raise LLMRequestRefused("HTTP 400: the prompt exceeds the context window")


def test_a_refused_first_prompt_is_the_providers_fault(fake_api, make_episode, role_backend,
                                                        episode_llm):
    strategy = build_strategy("cap", {}, ModelSettings(model="scripted"))
    with pytest.raises(LLMRequestRefused):
        strategy.run(make_episode("Put the red block on the green bowl"), fake_api,
                     episode_llm(role_backend({"tabletop_ui": refuse})))


def test_a_refused_request_built_from_model_output_ends_the_episode_as_a_code_error(
        fake_api, make_episode, role_backend, episode_llm):
    strategy = build_strategy("cap", {}, ModelSettings(model="scripted"))
    llm = episode_llm(role_backend({"tabletop_ui": f"helper({'x' * 50!r})\n", "fgen": refuse}))
    with pytest.raises(PolicyFailure) as failed:
        strategy.run(make_episode("Put the red block on the green bowl"), fake_api, llm)
    assert failed.value.status == "code_error"
    assert "the policy's own output caused" in failed.value.reason
    assert [e.kind for e in failed.value.trace] == ["llm_call"]


def test_a_refused_request_of_running_code_is_a_code_error_even_when_caught(
        fake_api, make_episode, role_backend, episode_llm):
    strategy = build_strategy("cap", {}, ModelSettings(model="scripted"))
    program = ("try:\n    parse_obj_name('the red one', '')\nexcept Exception:\n    pass\n"
               "put_first_on_second('red block', 'green bowl')\n")
    llm = episode_llm(role_backend({"tabletop_ui": program, "parse_obj_name": refuse}))
    result = strategy.run(make_episode("Put the red block on the green bowl"), fake_api, llm)
    assert result.status == "code_error"
    assert "the policy's own output caused" in (result.error or "")
    assert fake_api.moves == [("red block", "green bowl")]

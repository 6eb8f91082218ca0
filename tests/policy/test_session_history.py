"""Earlier exchanges of a `capbench chat` session reach each model strategy's model, and a
benchmark episode (no history) sends exactly what it sent before."""

from __future__ import annotations

from typing import Any

import pytest

from capbench.llm.base import ModelSettings
from capbench.policy.base import Exchange, with_history
from capbench.policy.registry import build_strategy

EARLIER = Exchange(
    instruction="put the red block in the green bowl",
    positions=(("red block", -0.1, -0.4), ("blue block", 0.1, -0.6), ("green bowl", 0.0, -0.5)),
    code="objects = ['red block', 'blue block', 'green bowl']\n"
         "put_first_on_second('red block', 'green bowl')\n",
)
NOW = "Pick up the blue block and place it on the red block"


def strategy(name: str) -> Any:
    return build_strategy(name, {}, ModelSettings(model="scripted"))


def first_request(name: str, history: tuple[Exchange, ...], fake_api: Any, make_episode: Any,
                  role_backend: Any, episode_llm: Any) -> list[dict[str, Any]]:
    backend = role_backend({})
    result = with_history(strategy(name), history).run(make_episode(NOW), fake_api,
                                                       episode_llm(backend))
    assert result.status == "completed", result.error
    assert fake_api.moves == [("blue block", "red block")]  # the new instruction is done
    return backend.requests[0].messages


def test_cap_shows_earlier_exchanges_after_its_examples_in_the_few_shot_format(
        fake_api, make_episode, role_backend, episode_llm) -> None:
    messages = first_request("cap", (EARLIER,), fake_api, make_episode, role_backend,
                             episode_llm)
    user = messages[-1]["content"]
    assert len(messages) == 2
    assert ("objects = ['red block', 'blue block', 'green bowl']\n"
            "# where they were: red block (-0.100, -0.400), blue block (0.100, -0.600), "
            "green bowl (0.000, -0.500)\n"
            "# put the red block in the green bowl.\n"
            "put_first_on_second('red block', 'green bowl')\n"
            "\nobjects = ['red block', 'blue block', 'green bowl']\n"
            f"# {NOW}.") in user


@pytest.mark.parametrize("name", ["cot", "multi_agent"])
def test_chat_strategies_get_earlier_exchanges_as_turns_before_the_instruction(
        name, fake_api, make_episode, role_backend, episode_llm) -> None:
    plain = first_request(name, (), fake_api, make_episode, role_backend, episode_llm)
    fake_api.moves.clear()
    messages = first_request(name, (EARLIER,), fake_api, make_episode, role_backend,
                             episode_llm)
    added = [m for m in messages if m not in plain]
    assert [m["role"] for m in added] == ["user", "assistant"]
    assert added[0]["content"].endswith("# put the red block in the green bowl.")
    assert added[1]["content"] == ("```python\nput_first_on_second('red block', "
                                   "'green bowl')\n```")
    assert messages.index(added[1]) < len(messages) - 1  # the instruction comes after


@pytest.mark.parametrize("name", ["cap", "cot", "multi_agent"])
def test_no_history_sends_what_a_benchmark_episode_always_sent(name) -> None:
    model = strategy(name)
    assert with_history(model, ()) is model
    assert with_history(model, (EARLIER,)).history == (EARLIER,)
    assert model.history == ()


def test_the_oracle_asks_no_model_and_is_left_as_it_is() -> None:
    oracle = build_strategy("oracle", {}, None)
    assert with_history(oracle, (EARLIER,)) is oracle


def test_an_exchange_without_code_says_so() -> None:
    assert Exchange("wave", (), None).code_text() == "# (no code ran)\n"

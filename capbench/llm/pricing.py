"""Prices per token and cost estimates, for the budget and `capbench run --dry-run`.

A price comes from the config's `llm.prices` first (the user's word wins), then, for the
litellm backend, from litellm's bundled price map. The openai backend never loads litellm,
so it records costs from `llm.prices` alone, and its budget may count on nothing else (a
price the budget knew but the backend did not would never be spent). Estimates count
about 3 characters per token, which errs high for English prompts and code, so a budget
stops a little early rather than late; an image counts by OpenAI's tile formula.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from capbench.core.errors import ConfigError
from capbench.llm.content import prompt_image_tokens, without_image_bytes

CHARS_PER_TOKEN = 3


@dataclass(frozen=True)
class Price:
    """USD per token (not per million) for prompt and completion tokens."""

    prompt: float
    completion: float

    def cost(self, prompt_tokens: int, completion_tokens: int) -> float:
        return prompt_tokens * self.prompt + completion_tokens * self.completion


def price_of(
    model: str, prices: Mapping[str, tuple[float, float]], *, litellm_map: bool = True
) -> Price | None:
    """The price of `model`: `prices` (USD per million tokens) first, then (with
    `litellm_map`) litellm's map."""
    if model in prices:
        prompt_per_m, completion_per_m = prices[model]
        return Price(prompt_per_m / 1e6, completion_per_m / 1e6)
    if not litellm_map:
        return None
    from capbench.llm.litellm_backend import import_litellm

    litellm = import_litellm()
    bare = model.split("/", 1)[1] if "/" in model else model
    for name in (model, bare):
        entry = litellm.model_cost.get(name)
        if entry and "input_cost_per_token" in entry and "output_cost_per_token" in entry:
            return Price(float(entry["input_cost_per_token"]),
                         float(entry["output_cost_per_token"]))
    return None


def configured_cost(prices: Mapping[str, tuple[float, float]], prompt_tokens: int,
                    completion_tokens: int, *models: str) -> float | None:
    """USD for the tokens at `prices` (the config's) for the first of `models` it prices
    (the model asked for, then the one that answered); None when it prices none."""
    for model in models:
        price = price_of(model, prices, litellm_map=False)
        if price is not None:
            return price.cost(prompt_tokens, completion_tokens)
    return None


def require_prices(
    models: list[str], prices: Mapping[str, tuple[float, float]], *, litellm_map: bool = True
) -> dict[str, Price]:
    """Every model's price, or a `ConfigError` naming the first unpriced model and the fix.

    Without `litellm_map` (the openai backend), only `prices` can price a model.
    """
    found: dict[str, Price] = {}
    for model in models:
        price = price_of(model, prices, litellm_map=litellm_map)
        if price is None:
            source = ("litellm has no price for model" if litellm_map else
                      "the openai backend knows no price but llm.prices (it does not load "
                      "litellm's price map), and llm.prices has none for model")
            raise ConfigError(
                f"llm.max_cost_usd is set but {source} {model!r}, so the budget cannot hold; "
                f"add it to llm.prices, e.g. --set "
                f"'llm.prices={{{model}: {{prompt: 1.0, completion: 2.0}}}}' (USD per million "
                "tokens)"
            )
        found[model] = price
    return found


def estimate_tokens(value: Any) -> int:
    """Tokens of a prompt (messages, tools), estimated from its JSON length; an image
    counts by its size in pixels (`content.image_tokens`), not by its base64 text."""
    if isinstance(value, str):
        return -(-len(value) // CHARS_PER_TOKEN)
    text = json.dumps(without_image_bytes(value), ensure_ascii=False)
    return -(-len(text) // CHARS_PER_TOKEN) + prompt_image_tokens(value)

"""`capbench run --dry-run`: the plan, the calls and tokens it will take, and their cost.

Nothing reaches a provider. The expected calls and prompt tokens are measured, not
guessed: one episode of every planned cell runs here, in this process, with the strategy's
real prompts and the scripted stand-in answering (`build_backend(kind="scripted")`), and
every request it makes is counted. Prompt tokens are counted with litellm's tokenizer for
the request's model (here in the CLI, even for the openai backend, whose run never loads
litellm); completion tokens are the stand-in's answers, so a real model that reasons at
length writes more (hence the `max_tokens` bound beside it when it is set). A picture
(`observation: image`) counts by its size in pixels, by OpenAI's high-detail formula, in
litellm's tokenizer and in the estimate alike (docs/observation.md). Prices are the
run's: for the openai backend, `llm.prices` alone.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rich.table import Table

from capbench.llm.base import (
    PROVIDER_KINDS,
    BackendSpec,
    CallKey,
    LLMBackend,
    LLMRequest,
    LLMResponse,
)
from capbench.llm.content import image_tokens
from capbench.llm.pricing import Price, estimate_tokens, price_of
from capbench.run.episode import EpisodeRunner, plan_episodes

if TYPE_CHECKING:
    from rich.console import Console

    from capbench.run.config import RunConfig


@dataclass(frozen=True)
class ModelEstimate:
    """Expected use of one model over the whole plan."""

    model: str
    calls: float
    prompt_tokens: float
    completion_tokens: float
    price: Price | None

    @property
    def cost_usd(self) -> float | None:
        if self.price is None:
            return None
        return self.price.cost(round(self.prompt_tokens), round(self.completion_tokens))


@dataclass(frozen=True)
class Estimate:
    name: str
    strategy: str
    backend: str | None
    cells: dict[str, int]
    sampled: int
    models: tuple[ModelEstimate, ...]
    max_tokens: int | None
    # Prompt tokens each picture of the plan counts (`observation: image`), None without.
    image_tokens: int | None = None

    @property
    def episodes(self) -> int:
        return sum(self.cells.values())


class _Counting:
    """A backend that answers with `inner` and counts each request's tokens per model."""

    name = "dry-run"

    def __init__(self, inner: LLMBackend, count_tokens: bool) -> None:
        self.inner = inner
        self.count_tokens = count_tokens
        self.calls: Counter[str] = Counter()
        self.prompt: Counter[str] = Counter()
        self.completion: Counter[str] = Counter()
        self._lock = threading.Lock()

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        response = self.inner.complete(request, key)
        prompt = self._tokens(request)
        with self._lock:
            self.calls[request.model] += 1
            self.prompt[request.model] += prompt
            self.completion[request.model] += response.usage.completion_tokens
        return response

    def _tokens(self, request: LLMRequest) -> int:
        if not self.count_tokens:
            return estimate_tokens([request.messages, request.tools])
        from capbench.llm.litellm_backend import import_litellm

        litellm = import_litellm()
        try:
            return int(litellm.token_counter(model=request.model, messages=request.messages,
                                             tools=request.tools))
        except Exception:  # noqa: BLE001 (a tokenizer litellm lacks: fall back to the estimate)
            return estimate_tokens([request.messages, request.tools])


def estimate(config: RunConfig, *, limit: int | None = None) -> Estimate:
    """Measure one episode per planned cell and scale to the plan."""
    from capbench.llm import build_backend

    plan = plan_episodes(config, limit)
    cells = Counter(f"{ep.split}/{ep.template}" for ep in plan)
    llm = config.llm
    if llm is None:
        return Estimate(config.name, config.strategy.name, None, dict(cells), 0, (), None)
    spends = llm.backend in PROVIDER_KINDS
    counting = _Counting(build_backend(BackendSpec(kind="scripted")), count_tokens=spends)
    runner = EpisodeRunner(config, "dry-run", counting)
    samples = list({f"{ep.split}/{ep.template}": ep for ep in reversed(plan)}.values())
    try:
        for episode in samples:
            runner.run(episode)
    finally:
        runner.close()
    scale = len(plan) / max(len(samples), 1)
    prices = {m: (p.prompt, p.completion) for m, p in llm.prices.items()}
    litellm_map = llm.backend == "litellm"  # the openai backend's run knows llm.prices alone
    models = tuple(
        ModelEstimate(
            model=model, calls=counting.calls[model] * scale,
            prompt_tokens=counting.prompt[model] * scale,
            completion_tokens=counting.completion[model] * scale,
            price=price_of(model, prices, litellm_map=litellm_map) if spends
            else Price(0.0, 0.0),
        )
        for model in sorted(counting.calls)
    )
    shown = config.observation
    pictured = (image_tokens((shown.image_px, shown.image_px)) if shown.spec().shows_image
                else None)
    return Estimate(config.name, config.strategy.name, llm.backend, dict(cells), len(samples),
                    models, llm.max_tokens, pictured)


def print_estimate(console: Console, result: Estimate) -> None:
    plan = Table(title=f"{result.name}: the plan ({result.strategy})")
    plan.add_column("cell")
    plan.add_column("episodes", justify="right")
    for cell, count in result.cells.items():
        plan.add_row(cell, str(count))
    plan.add_row("[bold]total[/]", f"[bold]{result.episodes}[/]")
    console.print(plan)
    if result.backend is None:
        console.print("no model calls (oracle). Nothing was run.", highlight=False)
        return
    calls = Table(title=f"expected model use, measured on {result.sampled} episode(s), one per "
                        "cell, scaled to the plan")
    for column in ("model", "calls", "prompt tokens", "completion tokens", "USD"):
        calls.add_column(column, justify="left" if column == "model" else "right")
    for m in result.models:
        cost = "unknown: set llm.prices" if m.cost_usd is None else f"{m.cost_usd:.4f}"
        calls.add_row(m.model, f"{m.calls:,.0f}", f"{m.prompt_tokens:,.0f}",
                      f"{m.completion_tokens:,.0f}", cost)
    console.print(calls)
    costs = [m.cost_usd for m in result.models]
    total = "unknown" if None in costs else f"${sum(c for c in costs if c is not None):.4f}"
    notes = [f"expected cost {total} ({result.backend}"
             + ("; a replay or cached call costs nothing new)"
                if result.backend in PROVIDER_KINDS else "; spends nothing)")]
    if result.max_tokens is not None and result.models:
        calls_total = sum(m.calls for m in result.models)
        notes.append(f"completion tokens are the stand-in's answers; at most "
                     f"{calls_total * result.max_tokens:,.0f} with max_tokens {result.max_tokens}")
    else:
        notes.append("completion tokens are the stand-in's answers; a real model may write more")
    if result.image_tokens is not None:
        notes.append(f"a picture counts {result.image_tokens} prompt tokens in each call that "
                     "shows it (OpenAI's high-detail tiles; other providers count images their "
                     "own way)")
    console.print(". ".join(notes) + ". Nothing was called.", highlight=False, soft_wrap=True)

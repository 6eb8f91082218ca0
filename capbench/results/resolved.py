"""A run as settled once by the runner, kept in the manifest (`Manifest.run`).

The runner works out a config's derived settings in one place (`capbench.run.resolve`):
the label a report column shows, the strategy's options with their defaults, each role's
model, the prompt folder in use, the limits on one episode's model use, and the suite.
This is that value as the manifest keeps it, so a report reads what the run used
instead of working it out again (the report never imports the policy layer), and a
resume can refuse a run that would now resolve differently. Plain data only: this
module sits below the policy and run layers (docs/architecture.md).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ResolvedModel(_Frozen):
    """One role's model as the run's episodes ask for it (no secret: keys stay in the
    environment of the process that calls the provider)."""

    role: str = Field(description="'main', or the agent/LMP name `llm.agent_models` sets.")
    model: str
    backend: str = Field(description="litellm, openai, scripted or replay.")
    api_base: str | None = None
    temperature: float = 0.0
    max_tokens: int | None = None
    seed: int | None = None


class ResolvedLimits(_Frozen):
    """What one episode may use of the model (None: no cap)."""

    max_calls: int | None = None
    max_tokens: int | None = None
    max_cost_usd: float | None = Field(
        default=None, description="The episode's USD: llm.max_episode_cost_usd, else its "
        "share of llm.max_cost_usd (a budget a resume may raise).")


class ResolvedRun(_Frozen):
    """The settings a run's episodes use, worked out once before any episode runs."""

    label: str = Field(description="The run as a report column names it: the strategy, "
                       "what it is told, the model.")
    strategy: str
    options: dict[str, Any] = Field(
        description="The strategy's validated options, every default filled in.")
    model: str = Field(description="The model string each record carries (the strategy's "
                       "name for a run without a model).")
    backend: str | None = Field(description="The llm backend; None without a model.")
    models: list[ResolvedModel] = Field(default_factory=list)
    prompt_dir: str | None = Field(description="The prompt folder in use (None: the "
                                   "strategy shows no prompt).")
    limits: ResolvedLimits
    suite: str
    suite_seed: int


# Fields of a resolved run a resume may change: they follow from execution-only config
# fields (`llm.max_cost_usd`), never from what an episode is.
RESUMABLE_FIELDS = ("limits.max_cost_usd",)

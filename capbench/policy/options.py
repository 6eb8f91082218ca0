"""The options a strategy declares: one pydantic model per strategy (docs/strategies.md).

A config's `strategy.options` is validated against its strategy's model, so a typo or a
bad value is a `ConfigError` naming the field and the fix before any episode runs. The
models say, too, what a run label shows of them (`label_parts`) and what one episode may
use of the model (`episode_limits`), so that no table elsewhere repeats them per strategy.
A plug-in strategy subclasses `StrategyOptions` (it asks no model) or `ModelOptions`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from capbench.llm.base import EpisodeLimits

# Limits on one episode's model use, set well above what the strategies' honest programs
# were measured to need (docs/config.md, "Limits on model use per episode").
DEFAULT_MAX_CALLS = 60
DEFAULT_MAX_TOKENS_PER_EPISODE = 200_000
DEFAULT_FGEN_MAX_FUNCTIONS = 10


class StrategyOptions(BaseModel):
    """The options of a strategy that asks no model (the oracle, the baselines)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    time_limit_s: float = Field(
        default=20.0, gt=0, le=3600,
        description="Code-time budget of one episode: seconds all its model code may run in "
                    "total, time waiting on the robot or the model excluded.")

    def label_parts(self) -> list[str]:
        """What the run label shows after the strategy's name: what changes what a model
        sees (nothing, for a strategy that asks none)."""
        return []

    def episode_limits(self, max_cost_usd: float | None) -> EpisodeLimits:
        """What one episode may use of the model: nothing to limit without one."""
        return EpisodeLimits()


class ModelOptions(StrategyOptions):
    """Options shared by the strategies that ask a model."""

    prompt_dir: Path | None = Field(
        default=None, description="Folder of prompt files, relative to the config file "
        "(default: the prompts capbench ships with).")
    api_doc: bool = Field(
        default=True,
        description="Tell the model the robot API and its coordinate conventions "
        "(prompts/common/robot_api.txt, where a prompt has an `@api_doc` line).")
    max_calls: int = Field(
        default=DEFAULT_MAX_CALLS, ge=1, le=10_000,
        description="Model calls one episode may make in all, nested LMP calls of its code "
        "included; the call past it ends the episode as the policy's failure (model_limit).")
    max_tokens_per_episode: int = Field(
        default=DEFAULT_MAX_TOKENS_PER_EPISODE, ge=1,
        description="Tokens (prompt and completion) one episode's calls may use; no call "
        "starts once they reach it, and the episode fails (model_limit).")

    def label_parts(self) -> list[str]:
        return ["api_doc" if self.api_doc else "no api_doc"]

    def episode_limits(self, max_cost_usd: float | None) -> EpisodeLimits:
        """The caps on calls and tokens, and the episode's share of the run's budget."""
        return EpisodeLimits(
            max_calls=self.max_calls, max_tokens=self.max_tokens_per_episode,
            max_cost_usd=max_cost_usd,
            options=("strategy.options.max_calls", "strategy.options.max_tokens_per_episode",
                     "llm.max_episode_cost_usd"))

    def prompt_folder(self) -> Path:
        """The prompt folder in use: `prompt_dir`, else the prompts capbench ships with."""
        from capbench.policy.lmp import prompt_dir_or_default

        return prompt_dir_or_default(self.prompt_dir)


class CapOptions(ModelOptions):
    api_doc: bool = Field(
        default=False,
        description="Tell the model the robot API and its coordinate conventions "
        "(prompts/common/robot_api.txt); off by default, as in Code as Policies.")
    fewshot: Literal["script", "turns"] = Field(
        default="script",
        description="script: the few-shot examples and the query as one program to continue "
        "(CaP's form); turns: each example as a user/assistant pair (the usual chat port).")
    fgen_depth: int = Field(
        default=2, ge=0, le=6,
        description="How deep fgen may recurse writing undefined functions (0 turns it off).")
    fgen_max_functions: int = Field(
        default=DEFAULT_FGEN_MAX_FUNCTIONS, ge=1, le=1_000,
        description="New functions fgen may write at one level (depth) of an episode; code "
        "that needs more fails before any is written (model_limit).")

    def label_parts(self) -> list[str]:
        return [*super().label_parts(), f"fewshot {self.fewshot}"]


class CotOptions(ModelOptions):
    pass


class MultiAgentOptions(ModelOptions):
    tool_calling: bool = Field(
        default=True,
        description="Hand off through tool calls; false runs the agents in a fixed order.")
    max_repairs: int = Field(
        default=2, ge=0, le=10,
        description="Times the Executor may send an error back to the FunctionGenerator.")
    max_turns: int = Field(
        default=20, ge=5, le=100, description="Model calls the agent loop may make.")

    def label_parts(self) -> list[str]:
        return [*super().label_parts(), *([] if self.tool_calling else ["no tools"])]

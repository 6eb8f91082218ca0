"""Strategy names, their validated options, and how each is built.

Options come from a config's `strategy.options` mapping; each strategy has a pydantic
model for them, so a typo or a bad value is a `ConfigError` naming the field and the
fix before any episode runs. Strategy modules are imported only when built, so that
importing `capbench.policy` (e.g. for the robot API) stays light.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from capbench.core.errors import ConfigError
from capbench.llm.base import EpisodeLimits, ModelSettings
from capbench.policy.base import Strategy

STRATEGY_NAMES = ("oracle", "random", "shallow", "cap", "cot", "multi_agent")
# Strategies that script their code and ask no model: a config needs no `llm` section.
MODEL_FREE = ("oracle", "random", "shallow")
# Limits on one episode's model use, set well above what the strategies' honest programs
# were measured to need (docs/config.md, "Limits on model use per episode").
DEFAULT_MAX_CALLS = 60
DEFAULT_MAX_TOKENS_PER_EPISODE = 200_000
DEFAULT_FGEN_MAX_FUNCTIONS = 10


class OracleOptions(BaseModel):
    """The options of a strategy that asks no model (the oracle, the baselines)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    time_limit_s: float = Field(
        default=20.0, gt=0, le=3600,
        description="Code-time budget of one episode: seconds all its model code may run in "
                    "total, time waiting on the robot or the model excluded.")


class ModelOptions(OracleOptions):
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


OPTIONS: dict[str, type[OracleOptions]] = {
    "oracle": OracleOptions, "random": OracleOptions, "shallow": OracleOptions,
    "cap": CapOptions, "cot": CotOptions,
    "multi_agent": MultiAgentOptions,
}


def strategy_option_fields(name: str) -> dict[str, str]:
    """Each option of strategy `name` with its description, for docs and `validate`."""
    model = OPTIONS[_known(name)]
    return {field: info.description or "" for field, info in model.model_fields.items()}


def validate_options(name: str, options: Mapping[str, Any]) -> OracleOptions:
    """`options` as strategy `name`'s pydantic model; problems become a `ConfigError`."""
    model = OPTIONS[_known(name)]
    try:
        return model.model_validate(dict(options))
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            field = ".".join(str(p) for p in err["loc"]) or "(all)"
            if err["type"] == "extra_forbidden":
                valid = ", ".join(model.model_fields) or "none"
                problems.append(f"strategy.options.{field}: not an option of {name!r} "
                                f"(valid: {valid})")
            else:
                problems.append(f"strategy.options.{field}: {err['msg']} "
                                f"(got {err.get('input')!r})")
        raise ConfigError("; ".join(problems)) from None


def strategy_label(name: str, options: Mapping[str, Any]) -> str:
    """The strategy as a run label shows it: its name and what it is told.

    E.g. "cap (no api_doc, fewshot script)", "multi_agent (api_doc, no tools)"; the
    settings that change what the model sees are part of what a number means.
    """
    opts = validate_options(name, options)
    if not isinstance(opts, ModelOptions):
        return name
    parts = ["api_doc" if opts.api_doc else "no api_doc"]
    if isinstance(opts, CapOptions):
        parts.append(f"fewshot {opts.fewshot}")
    if isinstance(opts, MultiAgentOptions) and not opts.tool_calling:
        parts.append("no tools")
    return f"{name} ({', '.join(parts)})"


def episode_limits(name: str, options: Mapping[str, Any],
                   max_cost_usd: float | None = None) -> EpisodeLimits:
    """What one episode of strategy `name` may use of the model (the oracle uses none);
    `max_cost_usd` is the episode's share of the run's budget, if it has one."""
    opts = validate_options(name, options)
    if not isinstance(opts, ModelOptions):
        return EpisodeLimits()
    return EpisodeLimits(
        max_calls=opts.max_calls, max_tokens=opts.max_tokens_per_episode,
        max_cost_usd=max_cost_usd,
        options=("strategy.options.max_calls", "strategy.options.max_tokens_per_episode",
                 "llm.max_episode_cost_usd"))


def build_strategy(name: str, options: Mapping[str, Any],
                   settings: ModelSettings | None) -> Strategy:
    """The strategy `name` with validated `options`; model strategies need `settings`."""
    opts = validate_options(name, options)
    if name in MODEL_FREE:
        return _model_free(name, opts.time_limit_s)
    if settings is None:
        raise ConfigError(f"strategy {name!r} needs a model: set `model:` in the config")
    assert isinstance(opts, ModelOptions)
    return _BUILDERS[name](opts, settings)


def _known(name: str) -> str:
    if name not in OPTIONS:
        raise ConfigError(f"strategy.name: unknown strategy {name!r}; "
                          f"choose one of {', '.join(STRATEGY_NAMES)}")
    return name


def _model_free(name: str, time_limit_s: float) -> Strategy:
    if name == "oracle":
        from capbench.policy.strategies.oracle import OracleStrategy

        return OracleStrategy(time_limit_s=time_limit_s)
    from capbench.policy.strategies.baselines import RandomStrategy, ShallowStrategy

    return (RandomStrategy if name == "random" else ShallowStrategy)(time_limit_s=time_limit_s)


def _prompt_dir(opts: ModelOptions) -> Path:
    from capbench.policy.lmp import prompt_dir_or_default

    return prompt_dir_or_default(opts.prompt_dir)


def _cap(opts: ModelOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.cap import CapPrompts, CapStrategy

    assert isinstance(opts, CapOptions)
    prompts = CapPrompts.load(_prompt_dir(opts), api_doc=opts.api_doc, fewshot=opts.fewshot)
    return CapStrategy(settings=settings, prompts=prompts, fgen_depth=opts.fgen_depth,
                       fgen_max_functions=opts.fgen_max_functions,
                       time_limit_s=opts.time_limit_s)


def _cot(opts: ModelOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.cot import CotStrategy

    return CotStrategy.from_prompts(settings, _prompt_dir(opts), opts.time_limit_s,
                                    api_doc=opts.api_doc)


def _multi_agent(opts: ModelOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.multi_agent import ChainPrompts, MultiAgentStrategy

    assert isinstance(opts, MultiAgentOptions)
    prompts = ChainPrompts.load(_prompt_dir(opts), api_doc=opts.api_doc)
    return MultiAgentStrategy(settings=settings, prompts=prompts,
                              tool_calling=opts.tool_calling, max_repairs=opts.max_repairs,
                              max_turns=opts.max_turns, time_limit_s=opts.time_limit_s)


_BUILDERS: dict[str, Callable[[ModelOptions, ModelSettings], Strategy]] = {
    "cap": _cap, "cot": _cot, "multi_agent": _multi_agent,
}

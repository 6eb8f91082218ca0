"""Every strategy's one registration, and how a config's strategy name finds one.

A `StrategySpec` says all capbench needs of a strategy: its name, its options model
(`capbench.policy.options`: validation, run label, episode limits), how to build it,
whether it is handed the template key (the oracle), and the stand-in answerer of its
prompts for the `scripted` backend. The built-in strategies are declared in `BUILT_IN`;
their modules are imported only when one is built, so importing `capbench.policy` (e.g.
for the robot API) stays light. A name that is not built in is a plug-in
(docs/strategies.md): `module:Class`, or the name of a `capbench.strategies` entry point.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from capbench.core.errors import ConfigError
from capbench.llm.base import EpisodeLimits, ModelSettings
from capbench.policy.observation import OBJECT_LIST, Observation
from capbench.policy.options import (
    DEFAULT_FGEN_MAX_FUNCTIONS,
    DEFAULT_MAX_CALLS,
    DEFAULT_MAX_TOKENS_PER_EPISODE,
    CapOptions,
    CotOptions,
    ModelOptions,
    MultiAgentOptions,
    StrategyOptions,
)

if TYPE_CHECKING:  # the contract's module imports the code process's check: not needed here
    from capbench.policy.base import Strategy

__all__ = [
    "BUILT_IN", "DEFAULT_FGEN_MAX_FUNCTIONS", "DEFAULT_MAX_CALLS",
    "DEFAULT_MAX_TOKENS_PER_EPISODE", "ENTRY_POINT_GROUP", "STRATEGY_NAMES", "StrategySpec",
    "build_strategy", "episode_limits", "find_strategy", "strategy_label",
    "strategy_option_fields", "validate_options",
]

# The entry-point group a package declares its strategies in (docs/strategies.md).
ENTRY_POINT_GROUP = "capbench.strategies"

Builder = Callable[[Any, "ModelSettings | None"], "Strategy"]


@dataclass(frozen=True)
class StrategySpec:
    """One strategy, declared once.

    `build` gets the validated options (an instance of `options`) and the model settings
    (None for a strategy that asks no model). It needs a model exactly when its options
    are `ModelOptions`. `reads_template`: it is handed the episode's template and
    attributes (`Brief.key`); only the oracle is. `standin`: "module:function" of the
    scripted backend's answerer of its prompts (`capbench.standin.Answerer`), if any.
    `suite_words_only`: it can attempt only the suite's instructions in their words (it
    reads them by the templates' patterns), so `capbench try`/`chat` refuse any other.
    """

    name: str
    options: type[StrategyOptions]
    build: Builder
    reads_template: bool = False
    standin: str | None = None
    suite_words_only: bool = False

    @property
    def model_free(self) -> bool:
        """It asks no model, so a config needs no `llm` section."""
        return not issubclass(self.options, ModelOptions)

    def validate(self, options: Mapping[str, Any] | StrategyOptions) -> StrategyOptions:
        """`options` as this strategy's model; problems become a `ConfigError` naming each
        field of `strategy.options` and what it accepts."""
        if isinstance(options, self.options):
            return options
        raw = options.model_dump(exclude_unset=True) if isinstance(
            options, StrategyOptions) else dict(options)
        try:
            return self.options.model_validate(raw)
        except ValidationError as exc:
            raise ConfigError("; ".join(self.problems(exc))) from None

    def problems(self, exc: ValidationError) -> list[str]:
        """Each of `exc`'s errors as 'strategy.options.<field>: what is wrong (the fix)'."""
        found = []
        for err in exc.errors():
            field = ".".join(str(p) for p in err["loc"]) or "(all)"
            if err["type"] == "extra_forbidden":
                valid = ", ".join(self.options.model_fields) or "none"
                found.append(f"strategy.options.{field}: not an option of {self.name!r} "
                             f"(valid: {valid})")
            else:
                found.append(f"strategy.options.{field}: {err['msg']} "
                             f"(got {err.get('input')!r})")
        return found

    def label(self, options: Mapping[str, Any] | StrategyOptions,
              observation: Observation = OBJECT_LIST) -> str:
        """The strategy as a run label shows it: its name and what it is told.

        E.g. "cap (no api_doc, fewshot script)", "multi_agent (api_doc, no tools)",
        "cot (api_doc, image)"; the settings that change what the model sees are part of
        what a number means.
        """
        seen = observation.label()
        parts = [*self.validate(options).label_parts(), *([seen] if seen else [])]
        return f"{self.name} ({', '.join(parts)})" if parts else self.name

    def episode_limits(self, options: Mapping[str, Any] | StrategyOptions,
                       max_cost_usd: float | None = None) -> EpisodeLimits:
        """What one episode may use of the model (a model-free strategy: nothing)."""
        return self.validate(options).episode_limits(max_cost_usd)

    def create(self, options: Mapping[str, Any] | StrategyOptions,
               settings: ModelSettings | None,
               observation: Observation = OBJECT_LIST) -> Strategy:
        """The strategy with validated `options`, showing its model the scene as
        `observation` says; a model strategy needs `settings`."""
        opts = self.validate(options)
        if self.model_free:
            return self.observing(self.build(opts, None), opts, observation)
        if settings is None:
            raise ConfigError(f"strategy {self.name!r} needs a model: set `model:` in the config")
        return self.observing(self.build(opts, settings), opts, observation)

    def observing(self, strategy: Strategy, opts: StrategyOptions,
                  observation: Observation) -> Strategy:
        """`strategy` showing `observation` (its note read from the strategy's prompt
        folder); a strategy without an `observation` field (one that asks no model, a
        plug-in) shows CaP's object list only."""
        if observation.mode == "objects":
            return strategy
        takes = dataclasses.is_dataclass(strategy) and "observation" in {
            f.name for f in dataclasses.fields(strategy)}
        if not takes or not isinstance(opts, ModelOptions):
            asks = "asks no model" if self.model_free else "takes no observation"
            raise ConfigError(
                f"observation.mode {observation.mode!r} is what a model is shown, and "
                f"strategy {self.name!r} {asks}: use it with cap, cot or multi_agent, or "
                "drop `observation`")
        return dataclasses.replace(strategy,  # type: ignore[type-var]
                                   observation=observation.with_note(opts.prompt_folder()))


def _oracle(opts: StrategyOptions, settings: ModelSettings | None) -> Strategy:
    from capbench.policy.strategies.oracle import OracleStrategy

    return OracleStrategy(time_limit_s=opts.time_limit_s)


def _random(opts: StrategyOptions, settings: ModelSettings | None) -> Strategy:
    from capbench.policy.strategies.baselines import RandomStrategy

    return RandomStrategy(time_limit_s=opts.time_limit_s)


def _shallow(opts: StrategyOptions, settings: ModelSettings | None) -> Strategy:
    from capbench.policy.strategies.baselines import ShallowStrategy

    return ShallowStrategy(time_limit_s=opts.time_limit_s)


def _cap(opts: CapOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.cap import CapPrompts, CapStrategy

    prompts = CapPrompts.load(opts.prompt_folder(), api_doc=opts.api_doc, fewshot=opts.fewshot)
    return CapStrategy(settings=settings, prompts=prompts, fgen_depth=opts.fgen_depth,
                       fgen_max_functions=opts.fgen_max_functions,
                       time_limit_s=opts.time_limit_s)


def _cot(opts: CotOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.cot import CotStrategy

    return CotStrategy.from_prompts(settings, opts.prompt_folder(), opts.time_limit_s,
                                    api_doc=opts.api_doc)


def _multi_agent(opts: MultiAgentOptions, settings: ModelSettings) -> Strategy:
    from capbench.policy.strategies.multi_agent import ChainPrompts, MultiAgentStrategy

    prompts = ChainPrompts.load(opts.prompt_folder(), api_doc=opts.api_doc)
    return MultiAgentStrategy(settings=settings, prompts=prompts,
                              tool_calling=opts.tool_calling, max_repairs=opts.max_repairs,
                              max_turns=opts.max_turns, time_limit_s=opts.time_limit_s)


BUILT_IN: dict[str, StrategySpec] = {spec.name: spec for spec in (
    StrategySpec("oracle", StrategyOptions, _oracle, reads_template=True,
                 suite_words_only=True),
    StrategySpec("random", StrategyOptions, _random),
    StrategySpec("shallow", StrategyOptions, _shallow, suite_words_only=True),
    StrategySpec("cap", CapOptions, _cap, standin="capbench.standin.cap:respond"),
    StrategySpec("cot", CotOptions, _cot, standin="capbench.standin.cot:respond"),
    StrategySpec("multi_agent", MultiAgentOptions, _multi_agent,
                 standin="capbench.standin.multi_agent:answer"),
)}
STRATEGY_NAMES = tuple(BUILT_IN)


def find_strategy(name: str) -> StrategySpec:
    """The registration of strategy `name`: built in, `module:Class`, or an entry point of
    `capbench.strategies`; anything else is a `ConfigError` naming `strategy.name`."""
    if name in BUILT_IN:
        return BUILT_IN[name]
    return _plug_in(name)


@cache
def _plug_in(name: str) -> StrategySpec:
    if ":" in name:
        module, _, attribute = name.partition(":")
        if not module or not attribute:
            raise ConfigError(f"strategy.name: {name!r} is not 'module:Class' "
                              "(e.g. mypkg.strategies:MyStrategy)")
        try:
            loaded = importlib.import_module(module)
        except Exception as exc:  # any failure of the researcher's module is theirs to see
            raise ConfigError(f"strategy.name: module {module!r} of {name!r} does not import "
                              f"({type(exc).__name__}: {exc}); install it or put it on "
                              "PYTHONPATH") from None
        if not hasattr(loaded, attribute):
            raise ConfigError(f"strategy.name: module {module!r} has no {attribute!r}; "
                              f"name a strategy class defined there")
        return spec_of(getattr(loaded, attribute), name)
    from importlib.metadata import entry_points  # only a plug-in's name pays for it

    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        installed = sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
        plug_ins = f"; installed plug-ins: {', '.join(installed)}" if installed else ""
        raise ConfigError(f"strategy.name: unknown strategy {name!r}; choose one of "
                          f"{', '.join(STRATEGY_NAMES)}{plug_ins}, or name your own as "
                          "'module:Class' (docs/strategies.md)")
    try:
        loaded = found[0].load()
    except Exception as exc:  # the plug-in's own failure, shown as it is
        raise ConfigError(f"strategy.name: the entry point {name!r} ({found[0].value}) does "
                          f"not load ({type(exc).__name__}: {exc})") from None
    return spec_of(loaded, name)


def spec_of(target: object, name: str) -> StrategySpec:
    """The registration a plug-in strategy makes, named `name` as the config names it.

    `target` is a `StrategySpec`, or a class with an `Options` attribute (a subclass of
    `StrategyOptions`), a `run` method, and a constructor taking `options` and
    `settings`; it may name a stand-in answerer in its `standin` attribute.
    """
    if isinstance(target, StrategySpec):
        return StrategySpec(name, target.options, target.build, standin=target.standin)
    options = getattr(target, "Options", None)
    if not (isinstance(target, type) and callable(getattr(target, "run", None))
            and isinstance(options, type) and issubclass(options, StrategyOptions)):
        raise ConfigError(
            f"strategy.name: {name!r} is not a strategy: a strategy is a class with a "
            "`run(brief, api, llm)` method and an `Options` attribute subclassing "
            "capbench.policy.options.StrategyOptions (docs/strategies.md)")
    standin = getattr(target, "standin", None)
    return StrategySpec(name, options, _constructor(target),
                        standin=standin if isinstance(standin, str) else None)


def _constructor(cls: type) -> Builder:
    def build(options: StrategyOptions, settings: ModelSettings | None) -> Strategy:
        strategy: Strategy = cls(options=options, settings=settings)
        return strategy

    return build


def validate_options(name: str, options: Mapping[str, Any] | StrategyOptions
                     ) -> StrategyOptions:
    """`options` as strategy `name`'s options model; problems become a `ConfigError`."""
    return find_strategy(name).validate(options)


def strategy_option_fields(name: str) -> dict[str, str]:
    """Each option of strategy `name` with its description, for docs and `validate`."""
    model = find_strategy(name).options
    return {field: info.description or "" for field, info in model.model_fields.items()}


def strategy_label(name: str, options: Mapping[str, Any] | StrategyOptions,
                   observation: Observation = OBJECT_LIST) -> str:
    """Strategy `name` as a run label shows it, e.g. "cap (no api_doc, fewshot script)"."""
    return find_strategy(name).label(options, observation)


def episode_limits(name: str, options: Mapping[str, Any] | StrategyOptions,
                   max_cost_usd: float | None = None) -> EpisodeLimits:
    """What one episode of strategy `name` may use of the model (the oracle uses none);
    `max_cost_usd` is the episode's share of the run's budget, if it has one."""
    return find_strategy(name).episode_limits(options, max_cost_usd)


def build_strategy(name: str, options: Mapping[str, Any] | StrategyOptions,
                   settings: ModelSettings | None,
                   observation: Observation = OBJECT_LIST) -> Strategy:
    """The strategy `name` with validated `options`, showing its model the scene as
    `observation` says; model strategies need `settings`."""
    return find_strategy(name).create(options, settings, observation)

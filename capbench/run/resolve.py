"""A run settled once: everything derived from a config, worked out in one place.

A config says what to run; the run needs more that follows from it: the strategy's
options with their defaults, the label a report column shows, each role's model, the
prompt folder in use and what it gives away (`capbench.run.contamination`), the limits on
one episode's model use, and whether the strategy builds at all (its prompts load).
`settle` works all of it out once, before anything runs. The runner writes the result
into the manifest (`capbench.results.resolved.ResolvedRun`), so a report reads the label
instead of asking the policy layer, and `capbench resume` refuses a run that would now
settle differently; workers get only its `EpisodeSpec`, never the `RunConfig`.
`capbench validate`, `capbench run --dry-run` and `try`/`chat` settle a config the same
way.

This is the one module that asks the config and the strategy registry for derived
settings (`RunConfig.label`, `RunConfig.episode_limits`, `scan_config`, `build_strategy`),
docs/architecture.md. A worker imports it to `build` its strategies, so what only
settling needs (the config's schema, yaml, the contamination scan, the manifest's
models) is imported by the functions that need it: about 80 ms of a worker's start-up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capbench.core.errors import RunError
from capbench.run.episode import EpisodeSpec

if TYPE_CHECKING:
    from capbench.policy.base import Strategy
    from capbench.results.resolved import ResolvedModel, ResolvedRun
    from capbench.results.rundir import Contamination
    from capbench.run.config import RunConfig
    from capbench.tasks import Episode


@dataclass(frozen=True)
class Settled:
    """A config settled: what the manifest keeps (`run`, `contamination`) and what each
    worker gets (`episode`)."""

    run: ResolvedRun
    contamination: Contamination | None
    episode: EpisodeSpec


def settle(config: RunConfig, episodes: Sequence[Episode] | None = None) -> Settled:
    """Check `config` beyond its schema and work out what its run uses; with `episodes`
    (the run's plan) the contamination scan also flags those that the prompts give away.

    A bad option, a missing prompt folder or cassette is a `ConfigError` here, before
    anything runs.
    """
    from capbench.results.resolved import ResolvedLimits, ResolvedRun
    from capbench.run.config import check_runnable
    from capbench.run.contamination import scan_config

    check_runnable(config)
    spec = episode_spec(config)
    build(spec)  # the strategy builds (its prompts load) once here, before any worker starts
    found = scan_config(config, episodes)
    limits = spec.limits
    run = ResolvedRun(
        label=config.label, strategy=spec.strategy, options=spec.options, model=spec.model,
        backend=None if spec.backend is None else spec.backend.kind, models=_models(config),
        prompt_dir=None if found is None else found.prompt_dir,
        limits=ResolvedLimits(max_calls=limits.max_calls, max_tokens=limits.max_tokens,
                              max_cost_usd=limits.max_cost_usd),
        suite=spec.suite, suite_seed=spec.suite_seed)
    return Settled(run=run, contamination=found, episode=spec)


def episode_spec(config: RunConfig) -> EpisodeSpec:
    """What an episode of `config` needs, and nothing else of the config."""
    from capbench.policy.registry import validate_options

    llm = config.llm
    options = validate_options(config.strategy.name, config.strategy.options)
    return EpisodeSpec(
        strategy=config.strategy.name, options=options.model_dump(mode="json"),
        settings=None if llm is None else llm.model_settings(),
        backend=None if llm is None else llm.backend_spec(),
        limits=config.episode_limits(), model=config.model_name,
        suite=config.tasks.suite, suite_seed=config.tasks.seed, perception=config.perception,
        observation=config.observation.spec())


def build(spec: EpisodeSpec) -> Strategy:
    """The strategy `spec` names (each episode slot builds its own: slots run in threads)."""
    from capbench.policy.registry import build_strategy

    return build_strategy(spec.strategy, spec.options, spec.settings, spec.observation)


def refuse_changed(directory: Path, settled: ResolvedRun | None, now: ResolvedRun) -> None:
    """Refuse to resume a run whose settled run differs from what its config settles to
    now (e.g. a capbench whose defaults or labels changed), naming each field; the ones a
    resume may change (`RESUMABLE_FIELDS`) are left out. A manifest written before runs
    were settled has none: its config alone decides."""
    from capbench.results.resolved import RESUMABLE_FIELDS
    from capbench.run.config import config_diff

    if settled is None:
        return
    diff = config_diff(settled.model_dump(mode="json"), now.model_dump(mode="json"),
                       ignore=RESUMABLE_FIELDS)
    if diff:
        raise RunError(
            f"cannot resume {directory}: its run was settled differently from how its config "
            "settles now; fields that differ (run -> now):\n  " + "\n  ".join(diff)
            + "\nresume it with the capbench that wrote it, or start a new run")


def _models(config: RunConfig) -> list[ResolvedModel]:
    from capbench.results.resolved import ResolvedModel

    llm = config.llm
    if llm is None:
        return []
    roles: dict[str, Any] = {"main": llm.model, **llm.agent_models}
    return [ResolvedModel(role=role, model=model, backend=llm.backend, api_base=llm.api_base,
                          temperature=llm.temperature, max_tokens=llm.max_tokens, seed=llm.seed)
            for role, model in roles.items()]

"""Experiment configs: the pydantic schema, YAML loading and `--set a.b=c` overrides.

A config is the whole description of a run, so `config.resolved.yaml` beside the results
is enough to repeat it. Every problem becomes a `ConfigError` (exit code 2) that names the
field, the bad value and what would be valid. Paths written in a config file resolve
relative to that file; paths given with `--set` resolve relative to the current directory.
Semantic checks that need the task suite or the strategy registry import them lazily, so
`capbench --help` stays fast.
"""

from __future__ import annotations

import difflib
import importlib.util
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from capbench.core.errors import ConfigError
from capbench.isolation.limits import DEFAULT_WORKER_MEMORY_BYTES
from capbench.llm.base import BackendSpec, EpisodeLimits, ModelSettings

# Dotted paths of the fields holding file paths (resolved against the config's directory).
PATH_FIELDS = ("llm.cassette", "output.dir", "strategy.options.prompt_dir")
# Fields that change how a run is executed but never its episodes or outcomes: a run may be
# resumed with different values.
EXECUTION_ONLY_FIELDS = (
    "execution.workers",
    "execution.in_flight",
    "execution.executor",
    "execution.ray_address",
    "llm.max_concurrency",
    "llm.max_cost_usd",
    "llm.stop_after_failed_calls",
    "output.dir",
)
# Without `llm.max_episode_cost_usd`, the share of `llm.max_cost_usd` one episode may spend:
# a fan-out episode cannot spend the run's whole budget (docs/config.md).
EPISODE_BUDGET_SHARE = 0.1


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StrategyConfig(_Section):
    """Which strategy writes the robot code."""

    name: str = Field(description="A strategy name (policy.registry): oracle, cap, cot, ...")
    options: dict[str, Any] = Field(
        default_factory=dict, description="Strategy-specific options, validated by the strategy."
    )

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        from capbench.policy.registry import STRATEGY_NAMES

        if name not in STRATEGY_NAMES:
            raise ValueError(f"unknown strategy; valid: {', '.join(STRATEGY_NAMES)}")
        return name


class Price(_Section):
    """USD per million tokens, for models litellm has no price for (and every model of the
    openai backend, which knows no other prices)."""

    prompt: float = Field(ge=0, description="USD per million prompt tokens.")
    completion: float = Field(ge=0, description="USD per million completion tokens.")


class LLMConfig(_Section):
    """The model behind the strategy and how to reach it."""

    backend: Literal["litellm", "openai", "scripted", "replay"] = Field(
        description="litellm: any provider litellm reaches; openai: a lean client for "
        "OpenAI-compatible servers (vLLM, llama.cpp, Ollama, SGLang, OpenAI), without litellm; "
        "scripted: the deterministic stand-in; replay: answers only from `cassette`."
    )
    model: str = Field(description="Provider model string, e.g. 'openai/gpt-4o'; for the "
                       "openai backend 'openai/<name>' or '<name>' as the server names it.")
    temperature: float = Field(default=0.0, ge=0.0, le=2.0)
    max_tokens: int | None = Field(default=None, ge=1)
    seed: int | None = Field(default=None, description="Sampling seed passed to the provider.")
    api_base: str | None = Field(default=None, description="URL of an OpenAI-compatible server.")
    cassette: Path | None = Field(default=None, description="JSONL cassette of recorded calls.")
    cassette_mode: Literal["record", "cache"] | None = Field(
        default=None, description="For litellm/openai/scripted: record every call, or answer "
        "from the cassette when it can and record the rest (a cache)."
    )
    agent_models: dict[str, str] = Field(
        default_factory=dict, description="Per agent/LMP model, e.g. {ObjectParser: openai/...}."
    )
    prices: dict[str, Price] = Field(default_factory=dict, description="model -> Price.")
    timeout_s: float = Field(default=60.0, gt=0, description="Per-request timeout.")
    max_retries: int = Field(default=5, ge=0, description="Retries on rate limits, 5xx, timeouts.")
    max_concurrency: int | None = Field(
        default=None, ge=1, description="Cap on concurrent requests per model across the run; "
        "default: no cap beyond execution.in_flight.")
    max_cost_usd: float | None = Field(
        default=None, gt=0, description="Budget of the run (all invocations) in USD: no new "
        "model call once spent plus in-flight cost would pass it. Needs a price per model.")
    stop_after_failed_calls: int = Field(
        default=5, ge=0, description="The circuit breaker: stop the run once this many model "
        "calls in a row have failed after their retries (at once when the key is rejected); "
        "0: never stop.")
    max_episode_cost_usd: float | None = Field(
        default=None, gt=0, description="USD one episode's new calls may cost: no call starts "
        "once they reach it (the policy's failure, model_limit). Default: a tenth of "
        "max_cost_usd when that is set, else none.")

    def episode_cost_cap(self) -> float | None:
        """The USD one episode may spend: its own cap, else its share of the budget."""
        if self.max_episode_cost_usd is not None:
            return self.max_episode_cost_usd
        return None if self.max_cost_usd is None else self.max_cost_usd * EPISODE_BUDGET_SHARE

    @model_validator(mode="after")
    def _cassette_consistent(self) -> LLMConfig:
        from capbench.llm.cassette import check_cassette_rules

        try:
            check_cassette_rules(self.backend, self.cassette, self.cassette_mode)
        except ConfigError as exc:  # re-raised as ValueError so pydantic adds the field path
            raise ValueError(str(exc)) from None
        return self

    def backend_spec(self) -> BackendSpec:
        return BackendSpec(
            kind=self.backend,
            cassette=self.cassette,
            cassette_mode=self.cassette_mode,
            timeout_s=self.timeout_s,
            max_retries=self.max_retries,
            max_concurrency=self.max_concurrency,
            prices={m: (p.prompt, p.completion) for m, p in self.prices.items()},
        )

    def model_settings(self) -> ModelSettings:
        return ModelSettings(
            model=self.model,
            temperature=self.temperature,
            max_tokens=self.max_tokens,
            api_base=self.api_base,
            seed=self.seed,
            agent_models=dict(self.agent_models),
        )


class CellConfig(_Section):
    """One (split, template) cell; also written as the string 'split/template'."""

    split: str
    template: str

    @model_validator(mode="before")
    @classmethod
    def _from_string(cls, value: Any) -> Any:
        if isinstance(value, str):
            split, sep, template = value.partition("/")
            if not sep:
                raise ValueError(f"'{value}' is not 'split/template' or {{split, template}}")
            return {"split": split, "template": template}
        return value

    @model_validator(mode="after")
    def _known(self) -> CellConfig:
        from capbench.tasks import Cell
        from capbench.tasks.episodes import validate_cell

        try:
            validate_cell(Cell(self.split, self.template))
        except ConfigError as exc:  # re-raised as ValueError so pydantic adds the field path
            raise ValueError(str(exc)) from None
        return self


class TasksConfig(_Section):
    """Which episodes to run."""

    suite: str = Field(default="table6", description="Suite name; also seeds the episodes.")
    cells: list[CellConfig] | None = Field(
        default=None, description="A subset of cells; default: every cell of the suite."
    )
    episodes_per_cell: int = Field(ge=1)
    seed: int = Field(default=0, description="Suite seed; episode seeds derive from it.")

    @field_validator("suite")
    @classmethod
    def _known_suite(cls, suite: str) -> str:
        from capbench.tasks import SUITES

        if suite not in SUITES:
            raise ValueError(f"unknown suite; valid: {', '.join(SUITES)}")
        return suite


class ExecutionConfig(_Section):
    """Where and how episodes run; none of it changes outcomes (but the time limit)."""

    workers: int = Field(
        default=1, ge=1, description="Simulator processes (about one per core); Ray actors "
        "under Ray.")
    in_flight: int | None = Field(
        default=None, ge=1, description="Episodes run at once, spread over the workers as "
        "threads; default: workers. Raise it for latency-bound (model) runs.")
    executor: Literal["local", "ray"] = "local"
    ray_address: str = Field(
        default="local", description="ray.init address, or 'local' to start a local Ray instance."
    )
    episode_time_limit_s: float = Field(
        default=300.0, gt=0, description="Wall seconds before an episode is killed (timeout)."
    )
    memory_limit_mb: int | None = Field(
        default=DEFAULT_WORKER_MEMORY_BYTES // 2**20, ge=256,
        description="Address-space limit per local worker (isolation.limits); null for none.",
    )


    @property
    def in_flight_episodes(self) -> int:
        return self.workers if self.in_flight is None else self.in_flight


class OutputConfig(_Section):
    dir: Path | None = Field(default=None, description="Run directory; default results/<name>.")


class RunConfig(_Section):
    """A whole experiment."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", description="Run name.")
    strategy: StrategyConfig
    llm: LLMConfig | None = Field(
        default=None, description="Required unless the strategy asks no model (oracle, random, "
        "shallow).")
    tasks: TasksConfig
    execution: ExecutionConfig = Field(default_factory=ExecutionConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)

    @model_validator(mode="after")
    def _llm_needed(self) -> RunConfig:
        from capbench.policy.registry import MODEL_FREE

        if self.strategy.name not in MODEL_FREE and self.llm is None:
            raise ValueError(f"strategy '{self.strategy.name}' needs an llm section")
        return self

    @property
    def output_dir(self) -> Path:
        """The run directory: `output.dir`, else the run's name, `results/<name>`, where
        each run gets a fresh directory of its own (`capbench.results.rundir.fresh_run_dir`)."""
        return self.output.dir if self.output.dir is not None else Path("results") / self.name

    def with_output(self, directory: Path) -> RunConfig:
        """This config writing into `directory`."""
        return self.model_copy(update={"output": self.output.model_copy(
            update={"dir": directory})})

    @property
    def models(self) -> tuple[str, ...]:
        """Every model the run may call: the main one and the per-agent ones."""
        if self.llm is None:
            return ()
        return tuple(dict.fromkeys([self.llm.model, *self.llm.agent_models.values()]))

    @property
    def label(self) -> str:
        """The run as a report column names it: the strategy, what it is told, the model."""
        from capbench.policy.registry import strategy_label

        return f"{strategy_label(self.strategy.name, self.strategy.options)} · {self.model_name}"

    def episode_limits(self) -> EpisodeLimits:
        """What each episode may use of the model: the strategy's caps on calls and tokens,
        and its share of the budget."""
        from capbench.policy.registry import episode_limits

        cost = None if self.llm is None else self.llm.episode_cost_cap()
        return episode_limits(self.strategy.name, self.strategy.options, cost)

    @property
    def model_name(self) -> str:
        """The model string an episode record carries."""
        return self.strategy.name if self.llm is None else self.llm.model

    def resolved(self) -> dict[str, Any]:
        """The config as written to `config.resolved.yaml` (paths absolute)."""
        data = self.model_dump(mode="json")
        data["output"]["dir"] = str(self.output_dir.resolve())
        return data


def load_config(path: Path, overrides: list[str] | tuple[str, ...] = ()) -> RunConfig:
    """Read a YAML config, apply `--set key=value` overrides and validate it."""
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a config is a mapping of sections (name, strategy, ...)")
    _resolve_paths(raw, path.resolve().parent)
    overridden = [_apply_override(raw, item) for item in overrides]
    return parse_config(raw, source=str(path), overridden=overridden)


def parse_config(
    raw: dict[str, Any], *, source: str = "config", overridden: list[str] | None = None
) -> RunConfig:
    """Validate a config mapping; `overridden` names the dotted keys set with --set."""
    try:
        return RunConfig.model_validate(raw)
    except ValidationError as exc:
        lines = [_describe(err, set(overridden or ())) for err in exc.errors()]
        raise ConfigError(f"{source}: invalid config\n  " + "\n  ".join(lines)) from None


def check_runnable(config: RunConfig) -> None:
    """Checks that need more than the schema: strategy options, cassette file, ray installed."""
    from capbench.policy.registry import build_strategy

    settings = None if config.llm is None else config.llm.model_settings()
    build_strategy(config.strategy.name, config.strategy.options, settings)
    if config.llm is not None:
        from capbench.llm.cassette import check_cassette_rules

        llm = config.llm
        check_cassette_rules(llm.backend, llm.cassette, llm.cassette_mode, file_must_exist=True)
    if config.execution.executor == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError(
            "execution.executor = 'ray' but ray is not installed: pip install -e '.[ray]'"
        )


def _resolve_paths(raw: dict[str, Any], base: Path) -> None:
    for dotted in PATH_FIELDS:
        *sections, key = dotted.split(".")
        values: Any = raw
        for section in sections:
            values = values.get(section) if isinstance(values, dict) else None
        if isinstance(values, dict) and isinstance(values.get(key), str):
            values[key] = str((base / Path(values[key]).expanduser()).resolve())


def _apply_override(raw: dict[str, Any], item: str) -> str:
    """Set one `a.b.c=value` in `raw` (value parsed as YAML); returns the dotted key."""
    dotted, sep, text = item.partition("=")
    keys = dotted.strip().split(".")
    if not sep or not all(keys):
        raise ConfigError(f"--set {item!r}: expected key=value, e.g. tasks.episodes_per_cell=5")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {item!r}: the value is not valid YAML: {exc}") from None
    node = raw
    for depth, key in enumerate(keys[:-1]):
        child = node.setdefault(key, {})
        if not isinstance(child, dict):
            where = ".".join(keys[: depth + 1])
            raise ConfigError(f"--set {item!r}: {where} is a value ({child!r}), not a section")
        node = child
    if dotted.strip() in PATH_FIELDS and isinstance(value, str):
        value = str(Path(value).expanduser().resolve())
    node[keys[-1]] = value
    return dotted.strip()


def _describe(err: Any, overridden: set[str]) -> str:
    loc = tuple(str(part) for part in err["loc"])
    field = ".".join(loc) or "config"
    from_set = any(field == key or field.startswith(key + ".") for key in overridden)
    origin = " (from --set)" if from_set else ""
    if err["type"] == "extra_forbidden":
        valid = _field_names(loc[:-1])
        close = difflib.get_close_matches(loc[-1], valid, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        where = ".".join(loc[:-1]) or "the top level"
        return f"{field}{origin}: unknown field{hint}; {where} accepts: {', '.join(valid)}"
    if err["type"] == "missing":
        return f"{field}: required field missing"
    message = err["msg"].removeprefix("Value error, ")
    value = err["input"]
    shown = f" = {value!r}" if isinstance(value, str | int | float | bool) else ""
    return f"{field}{shown}{origin}: {message}"


def _field_names(loc: tuple[str, ...]) -> list[str]:
    """Field names of the section at `loc` (for 'unknown field' hints)."""
    model: type[BaseModel] | None = RunConfig
    for part in loc:
        if part.isdigit():  # an item of a list of sections
            continue
        field = model.model_fields.get(part) if model is not None else None
        model = _model_of(field.annotation) if field is not None else None
    return list(model.model_fields) if model is not None else []


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model inside an annotation like `X`, `X | None` or `list[X] | None`."""
    if get_origin(annotation) is None and isinstance(annotation, type):
        return annotation if issubclass(annotation, BaseModel) else None
    for arg in get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def config_diff(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Fields whose values differ between two resolved configs, as 'field: old -> new'.

    Execution-only fields (workers, executor, output dir, ...) are ignored: they never
    change an episode's outcome.
    """
    old_flat, new_flat = _flatten(old), _flatten(new)
    keys = sorted(set(old_flat) | set(new_flat))
    return [
        f"{key}: {old_flat.get(key)!r} -> {new_flat.get(key)!r}"
        for key in keys
        if old_flat.get(key) != new_flat.get(key)
        and not any(key == f or key.startswith(f + ".") for f in EXECUTION_ONLY_FIELDS)
    ]


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(_flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat

"""Experiment configs: the pydantic schema, YAML loading and `--set a.b=c` overrides.

A config is the whole description of a run, so `config.resolved.yaml` beside the results
is enough to repeat it. Every problem becomes a `ConfigError` (exit code 2) that names the
field, the bad value and what would be valid. Paths written in a config file resolve
relative to that file; paths given with `--set` resolve relative to the current directory.
The strategy section is typed by its strategy (`StrategyConfig`'s variants, made from the
registrations of `capbench.policy.registry`); semantic checks that need the task suite
import it lazily, so `capbench --help` stays fast.
"""

from __future__ import annotations

import difflib
import importlib.util
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    create_model,
    field_serializer,
    field_validator,
    model_validator,
)

from capbench.core.errors import ConfigError
from capbench.core.scene import Perception
from capbench.isolation.limits import DEFAULT_WORKER_MEMORY_BYTES
from capbench.llm.base import BackendSpec, EpisodeLimits, ModelSettings
from capbench.policy.observation import DEFAULT_IMAGE_PX, OBJECT_LIST, Observation
from capbench.policy.options import StrategyOptions
from capbench.policy.registry import BUILT_IN, StrategySpec, find_strategy

if TYPE_CHECKING:
    from capbench.policy.base import Strategy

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
    """Which strategy writes the robot code, and its options (typed by the strategy).

    The config's `strategy` is one of this class's variants, chosen by `name`: one per
    built-in strategy, whose `options` is that strategy's model (`capbench.policy.options`),
    and `PlugInStrategyConfig` for any other name, whose options the plug-in's own model
    validates (docs/strategies.md).
    """

    name: str = Field(description="A strategy: oracle, random, shallow, cap, cot, "
                      "multi_agent, a `capbench.strategies` entry point, or 'module:Class'.")
    options: StrategyOptions = Field(
        default_factory=StrategyOptions,
        description="The strategy's options, validated by its options model.")

    @field_serializer("options")
    def _as_written(self, options: StrategyOptions) -> dict[str, Any]:
        """The options the config set, not the defaults, so that a resolved config reads
        as written and a resume compares like with like."""
        return options.model_dump(mode="json", exclude_unset=True)

    def spec(self) -> StrategySpec:
        """The strategy's registration (`capbench.policy.registry`)."""
        return find_strategy(self.name)

    def build(self, settings: ModelSettings | None,
              observation: Observation = OBJECT_LIST) -> Strategy:
        """The strategy itself, showing its model the scene as `observation` says; a model
        strategy needs the model's `settings`."""
        return self.spec().create(self.options, settings, observation)

    def label(self, observation: Observation = OBJECT_LIST) -> str:
        """The strategy as a run label shows it, e.g. "cap (no api_doc, fewshot script)",
        "cot (api_doc, image)"."""
        return self.spec().label(self.options, observation)


def _built_in_section(spec: StrategySpec) -> type[StrategyConfig]:
    """The config variant of a built-in strategy: its name, and its options model.

    Made from the registration, so a strategy is declared once; kept as a module global
    so that a pickled config (sent to a worker) finds its class.
    """
    section = create_model(
        f"{spec.name.title().replace('_', '')}StrategyConfig", __base__=StrategyConfig,
        __module__=__name__, name=(Literal[spec.name], ...),
        options=(spec.options, Field(default_factory=spec.options,
                                     description=f"Options of {spec.name}.")))
    globals()[section.__name__] = section
    return section


BUILT_IN_SECTIONS: dict[str, type[StrategyConfig]] = {
    name: _built_in_section(spec) for name, spec in BUILT_IN.items()}
_PLUG_IN = "plug-in"


class PlugInStrategyConfig(StrategyConfig):
    """A strategy that is not built in: its name finds it, its own model types its options."""

    @field_validator("name")
    @classmethod
    def _found(cls, name: str) -> str:
        try:
            find_strategy(name)
        except ConfigError as exc:  # re-raised as ValueError so pydantic adds the field path
            raise ValueError(str(exc).removeprefix("strategy.name: ")) from None
        return name

    @field_validator("options", mode="before")
    @classmethod
    def _typed(cls, options: Any, info: ValidationInfo) -> Any:
        name = info.data.get("name")
        if name is None:  # the name failed: its error says why
            return StrategyOptions()
        try:
            return find_strategy(name).validate(options if options is not None else {})
        except ConfigError as exc:
            raise ValueError(str(exc)) from None


def _variant(value: Any) -> str:
    """Which `StrategyConfig` variant a strategy section is: its name, if built in."""
    name = value.get("name") if isinstance(value, dict) else getattr(value, "name", None)
    return name if isinstance(name, str) and name in BUILT_IN_SECTIONS else _PLUG_IN


StrategySection = Annotated[
    Union[  # noqa: UP007 -- a union of a computed tuple of types
        tuple(Annotated[section, Tag(name)] for name, section in BUILT_IN_SECTIONS.items())
        + (Annotated[PlugInStrategyConfig, Tag(_PLUG_IN)],)],
    Discriminator(_variant),
]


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


class ObservationConfig(_Section):
    """What a model-based strategy is shown of the scene (docs/observation.md); also
    written as the mode alone, `observation: image`."""

    mode: Literal["objects", "image", "both"] = Field(
        default="objects", description="objects: CaP's `objects = [...]` line; image: the "
        "top camera's picture instead; both: the picture and the line.")
    image_px: int = Field(
        default=DEFAULT_IMAGE_PX, ge=64, le=2048, description="Width and height of the "
        "picture in pixels (512: one tile, 255 prompt tokens, by OpenAI's count).")

    @model_validator(mode="before")
    @classmethod
    def _from_mode(cls, value: Any) -> Any:
        return {"mode": value} if isinstance(value, str) else value

    def spec(self) -> Observation:
        return Observation(mode=self.mode, image_px=self.image_px)


class OutputConfig(_Section):
    dir: Path | None = Field(default=None, description="Run directory; default results/<name>.")


class RunConfig(_Section):
    """A whole experiment."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", description="Run name.")
    strategy: StrategySection
    llm: LLMConfig | None = Field(
        default=None, description="Required unless the strategy asks no model (oracle, random, "
        "shallow).")
    tasks: TasksConfig
    perception: Perception = Field(
        default="ground_truth", description="Where the robot API's object names and positions "
        "come from: the simulator's truth, or the top camera's RGB-D view through a colour and "
        "depth detector (misses and errors included; the checker still judges the truth). "
        "docs/perception.md.")
    execution: ExecutionConfig = Field(default_factory=ExecutionConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)
    observation: ObservationConfig = Field(default_factory=ObservationConfig)

    @model_validator(mode="after")
    def _llm_needed(self) -> RunConfig:
        if not self.strategy.spec().model_free and self.llm is None:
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
        """The run as a report column names it: the strategy, what it is told (the
        observation included), the model, and "· camera" under camera perception."""
        seen = "" if self.perception == "ground_truth" else f" · {self.perception}"
        return f"{self.strategy.label(self.observation.spec())} · {self.model_name}{seen}"

    def episode_limits(self) -> EpisodeLimits:
        """What each episode may use of the model: the strategy's caps on calls and tokens,
        and its share of the budget."""
        cost = None if self.llm is None else self.llm.episode_cost_cap()
        return self.strategy.options.episode_limits(cost)

    def build_strategy(self) -> Strategy:
        """The configured strategy, with the model settings it needs."""
        return self.strategy.build(None if self.llm is None else self.llm.model_settings(),
                                   self.observation.spec())

    @property
    def model_name(self) -> str:
        """The model string an episode record carries."""
        return self.strategy.name if self.llm is None else self.llm.model

    def resolved(self) -> dict[str, Any]:
        """The config as written to `config.resolved.yaml` (paths absolute). CaP's object
        list, the default observation, writes no `observation` section, so a run written
        before the section existed resumes with the config it was run with."""
        data = self.model_dump(mode="json")
        data["output"]["dir"] = str(self.output_dir.resolve())
        if self.observation == ObservationConfig():
            del data["observation"]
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
    """Checks that need more than the schema but not the strategy: the cassette file, ray
    installed. `capbench.run.resolve.settle` runs them with the strategy's own."""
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
    tagged = tuple(str(part) for part in err["loc"])
    loc = _without_variant(tagged)
    field = ".".join(loc) or "config"
    from_set = any(field == key or field.startswith(key + ".") for key in overridden)
    origin = " (from --set)" if from_set else ""
    if err["type"] == "extra_forbidden":
        valid = _field_names(tagged[:-1])
        close = difflib.get_close_matches(loc[-1], valid, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        where = ".".join(loc[:-1]) or "the top level"
        return f"{field}{origin}: unknown field{hint}; {where} accepts: {', '.join(valid)}"
    if err["type"] == "missing":
        return f"{field}: required field missing"
    message = err["msg"].removeprefix("Value error, ")
    if message.startswith(f"{field}."):  # a plug-in's options: each problem names its field
        return f"{message}{origin}"
    value = err["input"]
    shown = f" = {value!r}" if isinstance(value, str | int | float | bool) else ""
    return f"{field}{shown}{origin}: {message}"


def _without_variant(loc: tuple[str, ...]) -> tuple[str, ...]:
    """`loc` less the strategy variant's tag pydantic puts after `strategy`."""
    if len(loc) > 1 and loc[0] == "strategy" and (loc[1] in BUILT_IN_SECTIONS
                                                  or loc[1] == _PLUG_IN):
        return loc[:1] + loc[2:]
    return loc


def _field_names(loc: tuple[str, ...]) -> list[str]:
    """Field names of the section at `loc`, a location with its strategy variant's tag
    (for 'unknown field' hints)."""
    model: type[BaseModel] | None = RunConfig
    for depth, part in enumerate(loc):
        if part.isdigit():  # an item of a list of sections
            continue
        if depth == 1 and loc[0] == "strategy":  # the variant's tag
            model = BUILT_IN_SECTIONS.get(part, PlugInStrategyConfig)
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


def config_diff(old: dict[str, Any], new: dict[str, Any],
                ignore: tuple[str, ...] = EXECUTION_ONLY_FIELDS) -> list[str]:
    """Fields whose values differ between two resolved configs, as 'field: old -> new'.

    The `ignore` fields (and those below them) are left out: by default the execution-only
    ones (workers, executor, output dir, ...), which never change an episode's outcome.
    """
    old_flat, new_flat = _flatten(old), _flatten(new)
    keys = sorted(set(old_flat) | set(new_flat))
    return [
        f"{key}: {old_flat.get(key)!r} -> {new_flat.get(key)!r}"
        for key in keys
        if old_flat.get(key) != new_flat.get(key)
        and not any(key == f or key.startswith(f + ".") for f in ignore)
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

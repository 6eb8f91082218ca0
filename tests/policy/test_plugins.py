"""Strategies plug in: each is registered once, a config names a researcher's own strategy
as `module:Class` or an entry point, and every way that can go wrong is a config error
naming `strategy.name` or the option at fault (docs/strategies.md)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from capbench.core.errors import ConfigError
from capbench.llm.base import ModelSettings
from capbench.policy import registry
from capbench.policy.options import CapOptions, ModelOptions, StrategyOptions
from capbench.policy.registry import BUILT_IN, STRATEGY_NAMES, StrategySpec, find_strategy
from capbench.run.config import BUILT_IN_SECTIONS, PlugInStrategyConfig, parse_config

PLUG_IN = '''
from pydantic import Field

from capbench.policy.base import PolicyResult
from capbench.policy.options import ModelOptions, StrategyOptions
from capbench.policy.registry import StrategySpec


class EchoOptions(ModelOptions):
    greeting: str = Field(default="hello", min_length=1)

    def label_parts(self):
        return [f"greeting {self.greeting}"]


class Echo:
    Options = EchoOptions
    name = "echo"

    def __init__(self, options, settings):
        self.options, self.settings = options, settings

    def run(self, brief, api, llm):
        return PolicyResult(status="completed", code=None)


class Still:
    """Model-free: no llm section needed."""

    Options = StrategyOptions
    name = "still"

    def __init__(self, options, settings):
        self.options = options

    def run(self, brief, api, llm):
        return PolicyResult(status="completed", code=None)


class NoOptions:
    def run(self, brief, api, llm):
        return None


class NotRunnable:
    Options = StrategyOptions


SPEC = StrategySpec("whatever", StrategyOptions, lambda options, settings: Still(options, None),
                    reads_template=True)
not_a_class = 42


def talk(part, request, key, *, tool_calls):
    return "say('hi')", []


class Talker(Still):
    standin = "mine_strategies:talk"
'''


@pytest.fixture
def plug_in(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """A module of plug-in strategies on sys.path, under a name no other test uses."""
    (tmp_path / "mine_strategies.py").write_text(PLUG_IN)
    (tmp_path / "broken_strategies.py").write_text("raise RuntimeError('half-written')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._plug_in.cache_clear()
    yield "mine_strategies"
    registry._plug_in.cache_clear()


def config(strategy: dict, llm: bool = True) -> dict:
    raw = {"name": "plug", "strategy": strategy,
           "tasks": {"suite": "fig2", "episodes_per_cell": 1}}
    if llm:
        raw["llm"] = {"backend": "scripted", "model": "scripted"}
    return raw


def test_each_built_in_is_declared_once_and_the_config_is_made_from_the_declarations() -> None:
    assert STRATEGY_NAMES == ("oracle", "random", "shallow", "cap", "cot", "multi_agent")
    assert set(BUILT_IN) == set(BUILT_IN_SECTIONS) == set(STRATEGY_NAMES)
    assert {n for n, s in BUILT_IN.items() if s.model_free} == {"oracle", "random", "shallow"}
    assert [n for n, s in BUILT_IN.items() if s.reads_template] == ["oracle"]
    assert {n for n, s in BUILT_IN.items() if s.standin} == {"cap", "cot", "multi_agent"}
    assert {n for n, s in BUILT_IN.items() if s.suite_words_only} == {"oracle", "shallow"}
    for name, spec in BUILT_IN.items():
        section = BUILT_IN_SECTIONS[name]
        assert section.model_fields["options"].annotation is spec.options
        assert find_strategy(name) is spec


def test_a_built_in_config_carries_its_typed_options_and_writes_back_what_was_set() -> None:
    parsed = parse_config(config({"name": "cap", "options": {"fewshot": "turns"}}))
    assert isinstance(parsed.strategy.options, CapOptions)
    assert parsed.strategy.options.fewshot == "turns" and parsed.strategy.options.fgen_depth == 2
    assert parsed.resolved()["strategy"] == {"name": "cap", "options": {"fewshot": "turns"}}
    assert parsed.label == "cap (no api_doc, fewshot turns) · scripted"
    assert parsed.episode_limits().max_calls == 60
    assert parse_config(parsed.resolved()).strategy == parsed.strategy


@pytest.mark.parametrize(("strategy", "needles"), [
    ({"name": "cot", "options": {"max_call": 3}},
     ["strategy.options.max_call: unknown field (did you mean 'max_calls'?)",
      "strategy.options accepts: time_limit_s, prompt_dir, api_doc, max_calls"]),
    ({"name": "multi_agent", "options": {"max_repairs": 11}},
     ["strategy.options.max_repairs = 11", "less than or equal to 10"]),
    ({"name": "oracle", "options": {"api_doc": True}},
     ["strategy.options.api_doc: unknown field", "accepts: time_limit_s"]),
    ({"name": "caps"}, ["strategy.name = 'caps': unknown strategy 'caps'",
                        "oracle, random, shallow, cap, cot, multi_agent", "'module:Class'"]),
])
def test_a_bad_built_in_strategy_names_the_field_and_the_fix(strategy, needles) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(config(strategy))
    for needle in needles:
        assert needle in str(info.value), str(info.value)


def test_a_plug_in_class_loads_from_module_and_class_with_its_own_options(plug_in) -> None:
    parsed = parse_config(config({"name": f"{plug_in}:Echo", "options": {"greeting": "hi"}}))
    assert isinstance(parsed.strategy, PlugInStrategyConfig)
    assert type(parsed.strategy.options).__name__ == "EchoOptions"
    assert isinstance(parsed.strategy.options, ModelOptions)
    assert parsed.label == f"{plug_in}:Echo (greeting hi) · scripted"
    assert parsed.episode_limits().max_calls == 60
    assert parsed.resolved()["strategy"]["options"] == {"greeting": "hi"}
    strategy = parsed.build_strategy()
    assert type(strategy).__name__ == "Echo" and strategy.settings.model == "scripted"
    with pytest.raises(ConfigError, match=r"strategy .*:Echo' needs an llm section"):
        parse_config(config({"name": f"{plug_in}:Echo"}, llm=False))


def test_a_model_free_plug_in_needs_no_llm_and_a_spec_object_plugs_in_blind(plug_in) -> None:
    assert parse_config(config({"name": f"{plug_in}:Still"}, llm=False)).label == (
        f"{plug_in}:Still · {plug_in}:Still")
    spec = find_strategy(f"{plug_in}:SPEC")
    # A plug-in is never handed the template key, whatever its spec says.
    assert spec.name == f"{plug_in}:SPEC" and not spec.reads_template and spec.model_free


@pytest.mark.parametrize(("name", "options", "needles"), [
    ("{m}:Echo", {"greting": "hi"},
     ["strategy.options.greting: not an option of 'mine_strategies:Echo'", "greeting"]),
    ("{m}:Echo", {"greeting": ""}, ["strategy.options.greeting: String should have at least"]),
    ("{m}:NoOptions", {}, ["strategy.name = 'mine_strategies:NoOptions'", "is not a strategy",
                           "`Options` attribute subclassing"]),
    ("{m}:NotRunnable", {}, ["is not a strategy", "`run(brief, api, llm)` method"]),
    ("{m}:not_a_class", {}, ["is not a strategy"]),
    ("{m}:Missing", {}, ["strategy.name", "module 'mine_strategies' has no 'Missing'"]),
    ("no_such_module_anywhere:X", {},
     ["strategy.name", "module 'no_such_module_anywhere' of 'no_such_module_anywhere:X' does "
      "not import (ModuleNotFoundError", "PYTHONPATH"]),
    ("broken_strategies:X", {}, ["does not import (RuntimeError: half-written)"]),
    ("{m}:", {}, ["is not 'module:Class'"]),
    ("no_such_entry_point", {},
     ["strategy.name = 'no_such_entry_point': unknown strategy", "'module:Class'"]),
])
def test_a_plug_in_that_cannot_load_is_a_config_error_naming_the_field(
        plug_in, name, options, needles) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(config({"name": name.format(m=plug_in), "options": options}))
    assert info.value.exit_code == 2
    for needle in needles:
        assert needle in str(info.value), str(info.value)


def test_a_strategy_spec_validates_builds_and_labels_from_its_one_declaration() -> None:
    built = []
    spec = StrategySpec("mine", CapOptions, lambda o, s: built.append((o, s)) or "made")
    assert not spec.model_free
    assert spec.label({"api_doc": True}) == "mine (api_doc, fewshot script)"
    assert spec.create({"fgen_depth": 0}, ModelSettings(model="m")) == "made"
    assert built[0][0].fgen_depth == 0
    with pytest.raises(ConfigError, match="strategy 'mine' needs a model"):
        spec.create({}, None)
    with pytest.raises(ConfigError, match=r"strategy.options.fgen_depth: .*less than or equal"):
        spec.validate({"fgen_depth": 99})
    free = StrategySpec("free", StrategyOptions, lambda o, s: s)
    assert free.model_free and free.create({}, ModelSettings(model="m")) is None
    assert free.episode_limits({}).max_calls is None


def test_the_standin_answers_a_strategy_through_the_answerer_its_registration_names(
        plug_in) -> None:
    from capbench import standin
    from capbench.llm.base import CallKey, LLMRequest

    def request(role: str) -> LLMRequest:
        return ModelSettings(model="scripted").request(
            [{"role": "system", "content": f"Role: {role}\n"},
             {"role": "user", "content": "objects = ['red block', 'green bowl']\n# Pick up "
                                         "the red block and place it on the green bowl."}],
            agent="x")

    backend = standin.ScriptedBackend()
    key = CallKey(episode_id="e", ordinal=0)
    assert "put_first_on_second('red block', 'green bowl')" in backend.complete(
        request("cot/cot"), key).content
    assert backend.complete(request("nobody/x"), key).content.startswith(
        "# the scripted model answers only")
    # A plug-in's answerer is found by the name the prompt's `Role:` line gives, never by
    # a module path in it: a prompt's text imports nothing.
    assert find_strategy(f"{plug_in}:Talker").standin == f"{plug_in}:talk"
    assert standin.answerer(f"{plug_in}:Talker") is None


@pytest.fixture
def installed(plug_in, monkeypatch: pytest.MonkeyPatch) -> None:
    """Entry points as if packages declared them: one good, one broken, one named `cap`."""
    from importlib import metadata

    points = metadata.EntryPoints([
        metadata.EntryPoint("echo", f"{plug_in}:Echo", registry.ENTRY_POINT_GROUP),
        metadata.EntryPoint("cap", f"{plug_in}:Still", registry.ENTRY_POINT_GROUP),
        metadata.EntryPoint("broken", "broken_strategies:X", registry.ENTRY_POINT_GROUP),
    ])
    monkeypatch.setattr(metadata, "entry_points",
                        lambda group: points if group == registry.ENTRY_POINT_GROUP else ())


def test_an_entry_point_is_found_by_name_and_cannot_take_a_built_in_name(installed) -> None:
    parsed = parse_config(config({"name": "echo", "options": {"greeting": "hey"}}))
    assert parsed.label == "echo (greeting hey) · scripted"
    assert type(parsed.build_strategy()).__name__ == "Echo"
    assert find_strategy("cap") is BUILT_IN["cap"]  # a package cannot replace a built-in
    with pytest.raises(ConfigError, match=r"entry point 'broken' \(broken_strategies:X\) does "
                                          r"not load \(RuntimeError: half-written\)"):
        find_strategy("broken")
    with pytest.raises(ConfigError, match="installed plug-ins: broken, cap, echo"):
        parse_config(config({"name": "ecko"}))

"""Config schema, YAML loading and --set overrides: errors name the field, value and fix."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from capbench.cli import app
from capbench.core.errors import ConfigError
from capbench.run.config import config_diff, load_config, parse_config
from tests.run.fakes import base_config, write_config

REPO = Path(__file__).resolve().parents[2]


def flat(text: str) -> str:
    """CLI output without rich's line wrapping."""
    return " ".join(text.split())


def test_every_shipped_config_validates() -> None:
    configs = sorted((REPO / "configs").rglob("*.yaml"))
    assert len(configs) >= 11
    for path in configs:
        config = load_config(path)
        assert config.name, path


def test_demo_config_replays_a_cassette_in_fixtures() -> None:
    config = load_config(REPO / "configs" / "demo.yaml")
    assert config.llm is not None and config.llm.backend == "replay"
    assert config.llm.cassette == REPO / "fixtures" / "demo_cassette.jsonl"
    assert config.llm.cassette.is_file()


def test_paths_resolve_relative_to_the_config_file(tmp_path: Path) -> None:
    raw = base_config(tmp_path, output={"dir": "out/here"})
    raw["llm"] = {"backend": "scripted", "model": "scripted", "cassette": "tapes/c.jsonl",
                  "cassette_mode": "record"}
    (tmp_path / "sub").mkdir()
    config = load_config(write_config(tmp_path / "sub" / "c.yaml", raw))
    assert config.output_dir == tmp_path / "sub" / "out" / "here"
    assert config.llm is not None and config.llm.cassette == tmp_path / "sub" / "tapes" / "c.jsonl"


def test_default_output_dir_is_results_slash_name(tmp_path: Path) -> None:
    raw = base_config(tmp_path)
    del raw["output"]
    assert parse_config(raw).output_dir == Path("results") / "test"


def test_overrides_are_yaml_typed_and_nested(tmp_path: Path) -> None:
    path = write_config(tmp_path / "c.yaml", base_config(tmp_path))
    config = load_config(path, [
        "tasks.episodes_per_cell=5", "execution.memory_limit_mb=null", "name=other",
        "tasks.cells=[seen_attributes_seen_instructions/block_direction_of_bowl]",
        "output.dir=rel",
    ])
    assert config.tasks.episodes_per_cell == 5
    assert config.execution.memory_limit_mb is None
    assert config.name == "other"
    assert config.tasks.cells is not None and config.tasks.cells[0].template == (
        "block_direction_of_bowl"
    )
    assert config.output_dir == Path.cwd() / "rel"  # --set paths are relative to the cwd


@pytest.mark.parametrize(
    ("override", "needles"),
    [
        ("tasks.episode_per_cell=5", ["tasks.episode_per_cell", "unknown field",
                                      "did you mean 'episodes_per_cell'", "--set"]),
        ("tasks.episodes_per_cell=-1", ["tasks.episodes_per_cell", "-1", "greater than or equal"]),
        ("tasks.episodes_per_cell=many", ["tasks.episodes_per_cell", "'many'", "integer"]),
        ("execution.executor=slurm", ["execution.executor", "'slurm'", "'local' or 'ray'"]),
        ("tasks.suite=table7", ["tasks.suite", "'table7'", "fig2", "table6"]),
        ("strategy.name=gpt", ["strategy.name", "'gpt'", "oracle", "multi_agent"]),
        ("tasks.cells=[nowhere/pick_place]", ["tasks.cells.0", "unknown split", "nowhere"]),
        ("name.first=x", ["name", "not a section"]),
        ("tasks.seed", ["expected key=value"]),
        ("llm.backend=replay", ["llm", "model", "missing"]),
    ],
)
def test_bad_values_name_the_field_the_value_and_what_is_valid(
    tmp_path: Path, override: str, needles: list[str]
) -> None:
    path = write_config(tmp_path / "c.yaml", base_config(tmp_path))
    with pytest.raises(ConfigError) as info:
        load_config(path, [override])
    for needle in needles:
        assert needle in str(info.value), (needle, str(info.value))
    assert info.value.exit_code == 2


def test_section_level_rules(tmp_path: Path) -> None:
    raw = base_config(tmp_path, strategy={"name": "cap"})
    with pytest.raises(ConfigError, match="strategy 'cap' needs an llm section"):
        parse_config(raw)
    raw["llm"] = {"backend": "replay", "model": "m"}
    with pytest.raises(ConfigError, match="needs llm.cassette"):
        parse_config(raw)
    raw["llm"] = {"backend": "scripted", "model": "m", "cassette_mode": "cache"}
    with pytest.raises(ConfigError, match="needs llm.cassette"):
        parse_config(raw)


def test_unknown_top_level_section_lists_the_valid_ones(tmp_path: Path) -> None:
    raw = base_config(tmp_path)
    raw["executon"] = {"workers": 2}
    with pytest.raises(ConfigError) as info:
        parse_config(raw)
    message = str(info.value)
    assert "executon: unknown field (did you mean 'execution'?)" in message
    assert "name, strategy, llm, tasks, perception, execution, output" in message


def test_validate_command_exits_2_on_a_bad_config(tmp_path: Path) -> None:
    raw = base_config(tmp_path)
    raw["tasks"]["episodes_per_cel"] = 3
    path = write_config(tmp_path / "bad.yaml", raw)
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "tasks.episodes_per_cel: unknown field" in flat(result.output)

    good = write_config(tmp_path / "good.yaml", base_config(tmp_path))
    result = CliRunner().invoke(app, ["validate", str(good), "--set", "tasks.episodes_per_cell=2"])
    assert result.exit_code == 0, result.output
    assert "valid; 12 episodes (6 cells x 2, suite fig2)" in result.output


def test_validate_checks_strategy_options_and_cassette(tmp_path: Path) -> None:
    raw = base_config(tmp_path, strategy={"name": "multi_agent", "options": {"bogus": 1}})
    raw["llm"] = {"backend": "scripted", "model": "scripted"}
    path = write_config(tmp_path / "c.yaml", raw)
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "strategy.options" in flat(result.output)

    raw = base_config(tmp_path)
    raw["llm"] = {"backend": "replay", "model": "m", "cassette": "missing.jsonl"}
    path = write_config(tmp_path / "r.yaml", raw)
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "missing.jsonl" in flat(result.output) and "no such file" in flat(result.output)


def test_config_diff_ignores_execution_only_fields(tmp_path: Path) -> None:
    one = parse_config(base_config(tmp_path)).resolved()
    two = parse_config(base_config(tmp_path, execution={"workers": 7},
                                   output={"dir": str(tmp_path / "x")})).resolved()
    assert config_diff(one, two) == []
    three = parse_config(base_config(tmp_path, tasks={"seed": 3})).resolved()
    assert config_diff(one, three) == ["tasks.seed: 0 -> 3"]


def test_docs_describe_every_config_field() -> None:
    from capbench.run.config import (
        CellConfig,
        ExecutionConfig,
        LLMConfig,
        ObservationConfig,
        OutputConfig,
        Price,
        RunConfig,
        StrategyConfig,
        TasksConfig,
    )

    docs = (REPO / "docs" / "config.md").read_text(encoding="utf-8")
    sections = (RunConfig, StrategyConfig, LLMConfig, TasksConfig, ExecutionConfig, OutputConfig,
                ObservationConfig)
    for model in sections:
        for field in model.model_fields:
            assert f"| `{field}` |" in docs, f"docs/config.md lacks {model.__name__}.{field}"
    for model in (CellConfig, Price):
        for field in model.model_fields:
            assert field in docs

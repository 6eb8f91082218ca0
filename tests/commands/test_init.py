"""`capbench init`: a commented starter set that validates, and never overwrites by surprise."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from capbench.cli import app
from capbench.commands.init import slug
from capbench.run.config import load_config
from capbench.run.resolve import settle

runner = CliRunner()
DEFAULT_SET = ["demo.yaml", "demo_cassette.jsonl", "fig2_multi_agent_gpt-4o.yaml",
               "local_server.yaml", "table6_cap_gpt-4o.yaml"]


def test_init_writes_a_commented_starter_set_that_validates(tmp_path: Path) -> None:
    result = runner.invoke(app, ["init", str(tmp_path / "mine")])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == DEFAULT_SET
    strategies = {}
    for path in sorted((tmp_path / "mine").glob("*.yaml")):
        assert path.read_text().startswith("# "), f"{path.name} has no comment"
        config = load_config(path)
        settle(config)
        strategies[path.stem] = (config.strategy.name, config.tasks.suite, config.model_name)
    assert strategies == {
        "demo": ("multi_agent", "fig2", "scripted"),
        "fig2_multi_agent_gpt-4o": ("multi_agent", "fig2", "openai/gpt-4o"),
        "table6_cap_gpt-4o": ("cap", "table6", "openai/gpt-4o"),
        "local_server": ("cot", "fig2", "openai/local-model"),
    }
    demo = load_config(tmp_path / "mine" / "demo.yaml")
    assert demo.llm is not None and demo.llm.cassette == tmp_path / "mine" / "demo_cassette.jsonl"
    assert demo.tasks.episodes_per_cell == 5


def test_the_model_option_names_the_live_configs(tmp_path: Path) -> None:
    model = "anthropic/claude-3-5-sonnet:beta"
    result = runner.invoke(app, ["init", str(tmp_path), "--model", model])
    assert result.exit_code == 0, result.output
    fig2 = tmp_path / "fig2_multi_agent_claude-3-5-sonnet-beta.yaml"
    assert yaml.safe_load(fig2.read_text())["llm"]["model"] == model
    assert "ANTHROPIC_API_KEY" in fig2.read_text()
    assert load_config(fig2).name == "fig2_multi_agent_claude-3-5-sonnet-beta"


@pytest.mark.parametrize(("model", "short"), [
    ("openai/gpt-4o", "gpt-4o"), ("gpt-4o-mini", "gpt-4o-mini"),
    ("ollama/qwen2.5-coder:7b", "qwen2.5-coder-7b"), ("openai/", "openai"), ("///", "model"),
])
def test_slug_is_a_valid_run_name(model: str, short: str) -> None:
    assert slug(model) == short


def test_init_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    assert runner.invoke(app, ["init", str(tmp_path)]).exit_code == 0
    demo = tmp_path / "demo.yaml"
    demo.write_text("# my own edits\n")
    result = runner.invoke(app, ["init", str(tmp_path)])
    assert result.exit_code == 1
    assert "already exist" in result.output and "--force" in result.output
    assert demo.read_text() == "# my own edits\n"
    result = runner.invoke(app, ["init", str(tmp_path), "--force"])
    assert result.exit_code == 0, result.output
    assert demo.read_text().startswith("# The offline demo")


def test_init_refuses_a_model_that_is_not_one_word(tmp_path: Path) -> None:
    result = runner.invoke(app, ["init", str(tmp_path), "--model", "gpt 4o\nname: x"])
    assert result.exit_code == 1 and "not a litellm model string" in result.output
    assert not any(tmp_path.iterdir())


def test_init_into_a_file_is_a_clean_error(tmp_path: Path) -> None:
    target = tmp_path / "configs"
    target.write_text("not a folder")
    result = runner.invoke(app, ["init", str(target)])
    assert result.exit_code == 1 and "is a file, not a folder" in result.output


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_next_line_runs_again_and_again(tmp_path: Path) -> None:
    """`init`'s "next:" line (the README's quick start, with the starter demo) works on a
    second try: each run gets its own directory and the report reads the newest."""
    init = subprocess.run([sys.executable, "-m", "capbench", "init", "mine"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": "400"})
    assert init.returncode == 0, init.stderr
    (line,) = [text for text in init.stdout.splitlines() if text.startswith("next: ")]
    commands = [shlex.split(part) for part in line.removeprefix("next: ").split("&&")]
    assert [c[:2] for c in commands] == [["capbench", "run"], ["capbench", "report"]]
    for attempt in range(2):
        for command in commands:
            done = subprocess.run([sys.executable, "-m", "capbench", *command[1:]],
                                  cwd=tmp_path, capture_output=True, text=True, timeout=600)
            assert done.returncode == 0, (attempt, command, done.stderr)
        assert "multi_agent" in done.stdout  # the report of the newest run
    assert len(list((tmp_path / "results" / "demo").iterdir())) == 2

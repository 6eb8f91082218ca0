"""Where prompts and configs come from, and that config-relative paths follow the config."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from capbench.core.data import data_dir
from capbench.core.errors import ConfigError
from capbench.run.config import load_config
from capbench.run.resolve import settle

REPO = Path(__file__).resolve().parents[2]


def test_a_checkout_reads_its_own_top_level_folders() -> None:
    for name in ("prompts", "configs", "fixtures"):
        assert data_dir(name) == REPO / name


def _cot_config(folder: Path, **options: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "exp.yaml"
    config.write_text(yaml.safe_dump({
        "name": "exp", "strategy": {"name": "cot", "options": options},
        "llm": {"backend": "replay", "model": "scripted", "cassette": "calls.jsonl"},
        "tasks": {"suite": "fig2", "episodes_per_cell": 1},
    }))
    (folder / "calls.jsonl").write_text("")
    return config


def test_prompt_dir_and_cassette_resolve_against_the_config_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    shutil.copytree(REPO / "prompts", tmp_path / "exp" / "my_prompts")
    config = _cot_config(tmp_path / "exp", prompt_dir="my_prompts")
    monkeypatch.chdir(tmp_path)  # anywhere but the config's folder
    loaded = load_config(config)
    assert loaded.strategy.options.prompt_dir == tmp_path / "exp" / "my_prompts"
    assert loaded.llm is not None and loaded.llm.cassette == tmp_path / "exp" / "calls.jsonl"
    settle(loaded)


def test_a_missing_prompt_dir_names_the_field_and_the_fix(tmp_path: Path) -> None:
    config = _cot_config(tmp_path / "exp", prompt_dir="nowhere")
    with pytest.raises(ConfigError, match=r"nowhere does not exist; set strategy\.options\."
                                          r"prompt_dir .* relative to the config file"):
        settle(load_config(config))


def test_a_prompt_dir_given_with_set_resolves_against_the_current_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = _cot_config(tmp_path / "exp")
    monkeypatch.chdir(tmp_path)
    loaded = load_config(config, ["strategy.options.prompt_dir=here"])
    assert loaded.strategy.options.prompt_dir == tmp_path / "here"

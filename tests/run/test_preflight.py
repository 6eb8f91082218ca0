"""Before any episode: preflight (keys, servers, prices) and `capbench run --dry-run`."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from capbench.core.errors import ConfigError
from capbench.llm.base import BackendSpec
from capbench.llm.pricing import price_of
from capbench.run import runner
from capbench.run.config import parse_config
from capbench.run.dryrun import estimate
from tests.run.fakes import base_config

REPO = Path(__file__).resolve().parents[2]
CELLS = ["seen_attributes_seen_instructions/block_direction_of_bowl",
         "unseen_attributes_unseen_instructions/mismatched_bowls"]


def litellm_config(tmp_path: Path, **llm: object) -> dict:
    return base_config(tmp_path, strategy={"name": "cot"},
                       llm={"backend": "litellm", "model": "openai/gpt-4o", **llm},
                       tasks={"cells": CELLS, "episodes_per_cell": 3})


def test_a_missing_key_stops_the_run_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    config = parse_config(litellm_config(tmp_path))
    with pytest.raises(ConfigError, match="model 'openai/gpt-4o' needs OPENAI_API_KEY.*export"):
        runner.run(config, progress=False)
    assert not config.output_dir.exists()
    monkeypatch.setenv("OPENAI_API_KEY", "sk-capbench-PLANTED-preflight-0123")
    from capbench.run.preflight import preflight

    preflight(BackendSpec(kind="litellm"), ("openai/gpt-4o",), None)  # with the key: no error


def test_an_agent_model_is_checked_too(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-capbench-PLANTED-preflight-0123")
    monkeypatch.delenv("ANTHROPIC_API_KEY", raising=False)
    raw = litellm_config(tmp_path, agent_models={"cot": "anthropic/claude-3-5-sonnet-20240620"})
    with pytest.raises(ConfigError, match="claude-3-5-sonnet.*ANTHROPIC_API_KEY"):
        runner.run(parse_config(raw), progress=False)


def test_an_api_base_that_does_not_answer_stops_the_run(tmp_path: Path) -> None:
    config = parse_config(litellm_config(tmp_path, api_base="http://127.0.0.1:9/v1"))
    with pytest.raises(ConfigError, match="api_base http://127.0.0.1:9/v1 does not answer"):
        runner.run(config, progress=False)
    assert not config.output_dir.exists()


def test_a_budget_without_a_price_refuses_to_start(tmp_path: Path) -> None:
    raw = litellm_config(tmp_path, model="openai/no-such-model", api_base="http://127.0.0.1:9/v1",
                         max_cost_usd=1.0)
    with pytest.raises(ConfigError, match="no price for model 'openai/no-such-model'"):
        runner.run(parse_config(raw), progress=False)


@pytest.mark.slow
def test_fig2_without_a_key_exits_2_at_once() -> None:
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    done = subprocess.run(["capbench", "run", "configs/fig2/baseline_gpt-4o.yaml", "--output",
                           "/nonexistent/never-written", "--no-progress"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert "OPENAI_API_KEY" in done.stderr and "export" in done.stderr


@pytest.mark.slow
def test_dry_run_measures_calls_and_tokens_and_prices_them(tmp_path: Path) -> None:
    config = parse_config(litellm_config(tmp_path))
    result = estimate(config)
    assert result.cells == dict.fromkeys(CELLS, 3) and result.episodes == 6
    assert result.sampled == 2  # one episode per cell
    (model,) = result.models
    assert model.model == "openai/gpt-4o" and model.calls == 6  # cot: one call per episode
    assert model.prompt_tokens > 6 * 500  # the real prompts: system, scene, instruction
    price = price_of("openai/gpt-4o", {})
    assert price is not None and model.cost_usd == pytest.approx(
        price.cost(round(model.prompt_tokens), round(model.completion_tokens)))
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    done = subprocess.run(["capbench", "run", "configs/fig2/baseline_gpt-4o.yaml", "--dry-run",
                           "--limit", "2", "--output", str(tmp_path / "never")], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "total" in done.stdout and "Nothing was called" in done.stdout
    assert not (tmp_path / "never").exists()

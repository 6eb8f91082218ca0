"""`capbench run` through the litellm backend against a local OpenAI-compatible server.

The fake server (started here, on 127.0.0.1) answers every chat completion with the scripted
stand-in model's answer to the same request, so whole episodes run over real HTTP and
litellm, tool calls included, with no key and no internet: the path a researcher's
`openai/<name>` + `api_base` run takes. A second run over the same cache cassette must send
no request at all.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from capbench.results.record import EpisodeRecord
from tests.llm.fakes import answer_as_scripted_model, fake_openai

REPO = Path(__file__).resolve().parents[2]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    return subprocess.run(["capbench", *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.timeout(900)  # whole episodes over HTTP, twice: 88 s on a loaded 2-core machine
@pytest.mark.parametrize("strategy", ["cap", "multi_agent"])
def test_capbench_run_over_litellm_and_http_then_again_from_the_cache(
        tmp_path: Path, strategy: str) -> None:
    cassette = tmp_path / "cache.jsonl"
    with fake_openai(answer_as_scripted_model) as server:
        settings = [
            "--set", f"strategy.name={strategy}", "--set", "llm.backend=litellm",
            "--set", "llm.model=openai/local-scripted", "--set", f"llm.api_base={server.api_base}",
            "--set", f"llm.cassette={cassette}", "--set", "llm.cassette_mode=cache",
            "--set", "llm.prices={openai/local-scripted: {prompt: 1.0, completion: 2.0}}",
            "--limit", "4", "--no-progress",
        ]
        first = run_cli("run", "configs/ci.yaml", *settings, "--output", str(tmp_path / "a"))
        assert first.returncode == 0, first.stderr
        served = len(server.received)
        again = run_cli("run", "configs/ci.yaml", *settings, "--output", str(tmp_path / "b"))
        assert again.returncode == 0, again.stderr
        # Each run's preflight makes one 1-token call, outside the cassette; every episode's
        # call of the second run is answered from the cache.
        preflights = [r for r in server.received if r.body.get("max_tokens") == 1]
        assert len(preflights) == 2
        assert len(server.received) == served + 1

    def records(name: str) -> list[EpisodeRecord]:
        lines = (tmp_path / name / "episodes.jsonl").read_text().splitlines()
        return sorted((EpisodeRecord.model_validate_json(line) for line in lines),
                      key=lambda r: r.id)  # workers finish in any order

    live, cached = records("a"), records("b")
    assert [r.outcome for r in live] == ["success"] * 4, [r.reason for r in live]
    assert served - 1 == sum(r.usage.calls for r in live) > 0
    assert all(r.model == "openai/local-scripted" for r in live)
    # Cost from the config's price table: USD per million tokens.
    for r in live:
        expected = (r.usage.prompt_tokens * 1.0 + r.usage.completion_tokens * 2.0) / 1e6
        assert r.usage.cost_usd == pytest.approx(expected)
        assert r.usage.replayed_calls == 0
    assert [(r.id, r.outcome, r.code) for r in cached] == [
        (r.id, r.outcome, r.code) for r in live]
    assert all(r.usage.replayed_calls == r.usage.calls for r in cached)

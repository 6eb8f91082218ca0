"""Cassettes: record, strict replay with a helpful miss, cache, torn lines, concurrent appends."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from capbench.core.errors import ConfigError, LLMError, ReplayMissError
from capbench.llm.base import CallKey, EpisodeLLM, LLMBackend, LLMResponse
from capbench.llm.cassette import (
    CachingBackend,
    Cassette,
    RecordingBackend,
    ReplayBackend,
    cassette_key,
)
from tests.llm.fakes import EchoBackend, user_request

EPISODES = ("seen/pick_place/0", "seen/stack_all/1")
PROMPTS = ("Pick up the red block", "Now place it on the blue bowl", "Say done")


def run_episodes(backend: LLMBackend, prompts: tuple[str, ...] = PROMPTS) -> list[LLMResponse]:
    """Two episodes of three calls each, numbered as strategies number them."""
    responses = []
    for episode_id in EPISODES:
        llm = EpisodeLLM(backend=backend, episode_id=episode_id)
        responses += [llm.complete(user_request(text), caller="ui") for text in prompts]
    return responses


def test_record_then_replay_gives_identical_responses(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    inner = EchoBackend()
    recorded = run_episodes(RecordingBackend(inner, path))
    assert len(inner.calls) == 6
    assert len(path.read_text().splitlines()) == 6

    replayed = run_episodes(ReplayBackend(path))
    assert len(inner.calls) == 6  # nothing was asked again
    for old, new in zip(recorded, replayed, strict=True):
        assert new.replayed and not old.replayed
        assert new.model_dump(exclude={"replayed", "latency_s"}) == old.model_dump(
            exclude={"replayed", "latency_s"}
        )
        assert new.usage == old.usage and new.cost_usd == old.cost_usd


def test_cassette_lines_carry_the_documented_fields(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    request = user_request("hi", api_base="http://127.0.0.1:1/v1")
    RecordingBackend(EchoBackend(), path).complete(request, CallKey("ep", 2))
    line = json.loads(path.read_text())
    assert set(line) == {"version", "key", "episode_id", "ordinal", "request", "response",
                         "backend", "recorded_at"}
    assert (line["version"], line["episode_id"], line["ordinal"]) == (1, "ep", 2)
    assert line["key"] == cassette_key(request, CallKey("ep", 2))
    assert "api_base" not in line["request"] and line["backend"] == "echo"
    assert line["response"]["cost_usd"] == pytest.approx(0.0375)


def test_key_ignores_api_base_but_not_prompt_parameters_or_position() -> None:
    key = CallKey("ep", 0)
    base = cassette_key(user_request("hi"), key)
    assert cassette_key(user_request("hi", api_base="http://elsewhere/v1"), key) == base
    assert cassette_key(user_request("hi", temperature=0.7), key) != base
    assert cassette_key(user_request("hi"), CallKey("ep", 1)) != base
    assert cassette_key(user_request("hi"), CallKey("other", 0)) != base


def test_changed_prompt_fails_replay_with_the_nearest_request(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    run_episodes(RecordingBackend(EchoBackend(), path))
    changed = (PROMPTS[0], "Now place it on the green bowl", PROMPTS[2])
    with pytest.raises(ReplayMissError) as caught:
        run_episodes(ReplayBackend(path), changed)
    message = str(caught.value)
    assert "episode 'seen/pick_place/0'" in message and "call #1" in message
    assert "Nearest recorded request: call #1" in message
    assert "messages[1].content differs at character 20" in message
    assert "on the blue bowl'" in message and "on the green bowl'" in message


def test_changed_parameter_is_named_in_the_miss(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    RecordingBackend(EchoBackend(), path).complete(user_request("hi"), CallKey("ep", 0))
    with pytest.raises(ReplayMissError, match="temperature: recorded 0.0, now 0.5"):
        ReplayBackend(path).complete(user_request("hi", temperature=0.5), CallKey("ep", 0))


def test_unknown_episode_miss_says_so(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    run_episodes(RecordingBackend(EchoBackend(), path))
    with pytest.raises(ReplayMissError, match=r"no calls for this episode \(6 calls from 2"):
        ReplayBackend(path).complete(user_request("hi"), CallKey("unseen/line/3", 0))


def test_replay_needs_an_existing_cassette(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file to replay; record one first"):
        ReplayBackend(tmp_path / "missing.jsonl")


def test_cache_answers_hits_and_records_misses(tmp_path: Path) -> None:
    path = tmp_path / "cache.jsonl"
    first = EchoBackend()
    paid = run_episodes(CachingBackend(first, path))
    assert len(first.calls) == 6 and not any(r.replayed for r in paid)

    second = EchoBackend()
    again = run_episodes(CachingBackend(second, path))
    assert second.calls == []  # a repeated run pays for nothing
    assert all(r.replayed for r in again)
    assert [r.cost_usd for r in again] == [r.cost_usd for r in paid]

    third = EchoBackend()
    run_episodes(CachingBackend(third, path), (*PROMPTS, "One more question"))
    assert [key.ordinal for _, key in third.calls] == [3, 3]  # only the new calls
    assert len(path.read_text().splitlines()) == 8


def test_rerecording_replaces_the_old_answer(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    key = CallKey("ep", 0)
    RecordingBackend(EchoBackend(), path).complete(user_request("hi"), key)
    newer = EchoBackend()
    newer.complete = lambda request, key: LLMResponse(content="newer", model="echo-2")
    RecordingBackend(newer, path).complete(user_request("hi"), key)
    assert ReplayBackend(path).complete(user_request("hi"), key).content == "newer"


def test_torn_last_line_is_tolerated_and_repaired(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    run_episodes(RecordingBackend(EchoBackend(), path))
    whole = path.read_bytes()
    path.write_bytes(whole + whole.splitlines()[0][:57])  # a crash mid-write

    cassette = Cassette(path)
    cassette.refresh()
    assert len(cassette.entries) == 6
    RecordingBackend(EchoBackend(), path).complete(user_request("later"), CallKey("ep", 0))
    reread = Cassette(path)
    reread.refresh()
    assert len(reread.entries) == 7 and reread.torn_lines == 1
    assert ReplayBackend(path).complete(user_request("later"), CallKey("ep", 0)).replayed


def test_incompatible_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    RecordingBackend(EchoBackend(), path).complete(user_request("hi"), CallKey("ep", 0))
    line = json.loads(path.read_text())
    path.write_text(json.dumps({**line, "version": 99}) + "\n")
    with pytest.raises(LLMError, match="line 1 has schema version 99"):
        ReplayBackend(path)


APPENDER = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from capbench.llm.base import CallKey, LLMRequest, LLMResponse
    from capbench.llm.cassette import RecordingBackend

    class Big:
        name = "big"
        def complete(self, request, key):
            return LLMResponse(content=sys.argv[2] * 20_000, model="big")

    backend = RecordingBackend(Big(), Path(sys.argv[1]))
    for i in range(150):
        request = LLMRequest(model="big", messages=[{"role": "user", "content": str(i)}])
        backend.complete(request, CallKey(sys.argv[2], i))
    """
)


def test_concurrent_appends_from_two_processes_stay_intact(tmp_path: Path) -> None:
    path = tmp_path / "shared.jsonl"
    workers = [
        subprocess.Popen([sys.executable, "-c", APPENDER, str(path), worker])
        for worker in ("a", "b")
    ]
    assert [worker.wait(timeout=120) for worker in workers] == [0, 0]
    lines = path.read_bytes().splitlines()
    assert len(lines) == 300
    cassette = Cassette(path)
    cassette.refresh()
    assert cassette.torn_lines == 0 and len(cassette.entries) == 300
    assert {len(entries) for entries in cassette.by_episode.values()} == {150}

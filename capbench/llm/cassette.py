"""Cassettes: JSONL stores of model exchanges, for record, strict replay and caching.

One line per exchange (`CassetteEntry`), keyed by a hash of the canonical request plus the
episode id and the call's ordinal, so a replayed run asks the same questions in the same
order and gets the same answers. An image in a request is keyed and kept as the sha256 and
size of its bytes, never the bytes: a replay renders the same picture, and matches. A
run's cassette has one writer, the run's LLM gateway, whose threads (one per call in
flight) share one `Cassette`: its index is guarded by a lock, and each line is one
O_APPEND write under an exclusive `flock` (which also keeps two runs sharing a cache file
apart). A line torn by a crash is skipped on load. The format is documented in
docs/cassettes.md.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError

from capbench.core.errors import ConfigError, LLMError, ReplayMissError
from capbench.llm.base import CallKey, LLMBackend, LLMRequest, LLMResponse
from capbench.llm.content import without_image_bytes
from capbench.llm.miss import explain_miss
from capbench.llm.secrets import redact

CASSETTE_VERSION = 1
# Request fields that are not part of the key: where the model runs is not what it was asked.
UNKEYED_FIELDS = frozenset({"api_base"})


class CassetteEntry(BaseModel):
    """One recorded exchange: one line of a cassette."""

    version: int = Field(default=CASSETTE_VERSION, description="Cassette schema version.")
    key: str = Field(description="sha256 of the canonical request, episode id and ordinal.")
    episode_id: str
    ordinal: int = Field(description="The call's 0-based position within its episode.")
    request: dict[str, Any] = Field(description="The keyed request fields (no api_base).")
    response: LLMResponse = Field(description="The answer, with its recorded usage and cost.")
    backend: str = Field(description="The backend that answered ('litellm', 'openai', "
                         "'scripted').")
    recorded_at: str = Field(description="ISO-8601 UTC time of recording.")


def check_cassette_rules(kind: str, cassette: Path | None, mode: str | None, *,
                         file_must_exist: bool = False) -> None:
    """The one statement of how backend kind, cassette and mode go together.

    Raises `ConfigError` naming the `llm.` fields; the config schema, `build_backend` and
    the replay backend all call this, so the rules cannot drift apart.
    """
    if kind == "replay":
        if cassette is None:
            raise ConfigError("backend 'replay' needs llm.cassette (a recorded JSONL file)")
        if mode is not None:
            raise ConfigError(
                f"llm.cassette_mode {mode!r} is for litellm/openai/scripted; backend 'replay' "
                "only reads its cassette: drop cassette_mode"
            )
        if file_must_exist and not Path(cassette).is_file():
            raise ConfigError(
                f"llm.cassette = '{cassette}': no such file to replay; record one first "
                "(llm.cassette_mode: record or cache)"
            )
    elif mode is not None and cassette is None:
        raise ConfigError(f"llm.cassette_mode {mode!r} needs llm.cassette (a path)")
    elif cassette is not None and mode is None:
        raise ConfigError(
            "llm.cassette is set: also set llm.cassette_mode to record or cache (or "
            "llm.backend to replay, to answer from it)"
        )


def keyed_request(request: LLMRequest) -> dict[str, Any]:
    """The request as the key sees it: every field but `api_base`, JSON-ready, each
    image as the sha256 and size of its bytes (a cassette never holds an image)."""
    keyed: dict[str, Any] = without_image_bytes(
        request.model_dump(mode="json", exclude=set(UNKEYED_FIELDS)))
    return keyed


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def cassette_key(request: LLMRequest, key: CallKey) -> str:
    payload = {"request": keyed_request(request), "episode_id": key.episode_id,
               "ordinal": key.ordinal}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def _parse_line(raw: bytes) -> dict[str, Any] | None:
    """The JSON object on a line, or None for a torn (or otherwise unreadable) line."""
    try:
        value = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    return value if isinstance(value, dict) else None


class Cassette:
    """A cassette file: appends lines safely and keeps an index of what it has read.

    Reading is incremental (`refresh` continues from the last complete line), so a long
    run sees what other workers recorded since it started. A later entry for the same key
    replaces an earlier one, which is how re-recording over an old cassette works.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.entries: dict[str, CassetteEntry] = {}
        self.by_episode: dict[str, list[CassetteEntry]] = {}
        self.torn_lines = 0
        self._offset = 0
        self._line_no = 0
        self.lock = threading.RLock()

    def refresh(self) -> None:
        """Read the lines appended since the last refresh; skip torn ones."""
        with self.lock:
            self._refresh()

    def _refresh(self) -> None:
        if not self.path.exists():
            return
        with self.path.open("rb") as handle:
            handle.seek(self._offset)
            data = handle.read()
        end = data.rfind(b"\n") + 1
        complete, tail = data[:end], data[end:]
        for raw in complete.splitlines():
            self._line_no += 1
            self._ingest(raw)
        self._offset += end
        if tail and _parse_line(tail) is not None:  # a final line that lacks only its newline
            self._line_no += 1
            self._ingest(tail)
            self._offset += len(tail)

    def get(self, key: str) -> CassetteEntry | None:
        with self.lock:
            if key not in self.entries:
                self._refresh()
            return self.entries.get(key)

    def append(self, entry: CassetteEntry) -> None:
        """Append one line with a single O_APPEND write under an exclusive lock."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (redact(canonical_json(entry.model_dump(mode="json"))) + "\n").encode()
        fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            size = os.fstat(fd).st_size
            if size and os.pread(fd, 1, size - 1) != b"\n":  # a torn line left by a crash
                line = b"\n" + line
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)  # closing releases the lock

    def _ingest(self, raw: bytes) -> None:
        if not raw.strip():
            return
        value = _parse_line(raw)
        if value is None:
            self.torn_lines += 1
            return
        where = f"cassette {self.path}, line {self._line_no}"
        version = value.get("version")
        if version != CASSETTE_VERSION:
            raise LLMError(
                f"{where} has schema version {version!r}; this capbench reads version "
                f"{CASSETTE_VERSION}. Re-record the cassette with this version."
            )
        try:
            entry = CassetteEntry.model_validate(value)
        except ValidationError as exc:
            raise LLMError(f"{where} is not a valid cassette entry: {exc}") from None
        if entry.key in self.entries:
            episode = self.by_episode[entry.episode_id]
            episode.remove(self.entries[entry.key])
        self.entries[entry.key] = entry
        self.by_episode.setdefault(entry.episode_id, []).append(entry)


def replayed(entry: CassetteEntry, latency_s: float) -> LLMResponse:
    """The recorded answer, marked as replayed; usage and cost stay as recorded.

    Latency is the time this lookup took, so a run's timings tell what it spent.
    """
    return entry.response.model_copy(update={"replayed": True, "latency_s": latency_s})


class ReplayBackend:
    """Answers only from a cassette. A miss is a `ReplayMissError`; no model is ever called."""

    name = "replay"

    def __init__(self, cassette: Path) -> None:
        check_cassette_rules("replay", cassette, None, file_must_exist=True)
        self.cassette = Cassette(cassette)
        self.cassette.refresh()

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        started = time.monotonic()
        entry = self.cassette.get(cassette_key(request, key))
        if entry is None:
            with self.cassette.lock:
                message = explain_miss(self.cassette, keyed_request(request), key)
            raise ReplayMissError(redact(message))
        return replayed(entry, time.monotonic() - started)


class RecordingBackend:
    """Wraps a backend and appends every exchange to a cassette."""

    def __init__(self, inner: LLMBackend, cassette: Path | Cassette) -> None:
        self.inner = inner
        self.name = inner.name
        self.cassette = cassette if isinstance(cassette, Cassette) else Cassette(cassette)

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        response = self.inner.complete(request, key)
        self.cassette.append(
            CassetteEntry(
                key=cassette_key(request, key),
                episode_id=key.episode_id,
                ordinal=key.ordinal,
                request=keyed_request(request),
                response=response,
                backend=self.inner.name,
                recorded_at=datetime.now(timezone.utc).isoformat(timespec="seconds"),
            )
        )
        return response


class CachingBackend:
    """Answers from the cassette when it holds the call; otherwise asks `inner` and records.

    A repeated or resumed run thus pays for no call twice.
    """

    def __init__(self, inner: LLMBackend, cassette: Path) -> None:
        self.name = inner.name
        self.recorder = RecordingBackend(inner, cassette)
        self.cassette = self.recorder.cassette
        self.cassette.refresh()

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        started = time.monotonic()
        entry = self.cassette.get(cassette_key(request, key))
        if entry is not None:
            return replayed(entry, time.monotonic() - started)
        return self.recorder.complete(request, key)

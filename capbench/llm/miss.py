"""Why a strict replay missed: the nearest recorded request and how the new one differs.

A miss nearly always means the prompt or a parameter changed since recording, so the
message points at the first difference instead of printing two hashes.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from capbench.llm.base import CallKey

if TYPE_CHECKING:
    from capbench.llm.cassette import Cassette, CassetteEntry

_SNIPPET = 40
_HINT = "Re-record with cassette_mode: record (or cache) if the change is intended."


def explain_miss(cassette: Cassette, request: dict[str, Any], key: CallKey) -> str:
    """The message of a `ReplayMissError` for `request`, the keyed fields of the new call."""
    head = (
        f"replay miss: cassette {cassette.path} has no answer for episode {key.episode_id!r}, "
        f"call #{key.ordinal} (model {request.get('model')!r})."
    )
    candidates = cassette.by_episode.get(key.episode_id, [])
    if not candidates:
        return (
            f"{head} It holds no calls for this episode ({len(cassette.entries)} calls from "
            f"{len(cassette.by_episode)} episodes). {_HINT}"
        )
    nearest = min(candidates, key=lambda entry: _distance(entry, request, key.ordinal))
    differences = "; ".join(describe_differences(nearest.request, request)) or (
        "the request is identical, but it was recorded at another position in the episode"
    )
    return (
        f"{head} Nearest recorded request: call #{nearest.ordinal} of "
        f"{len(candidates)} recorded for this episode; {differences}. {_HINT}"
    )


def _distance(entry: CassetteEntry, request: dict[str, Any], ordinal: int) -> tuple[int, int]:
    """Fewest differing fields first, then closeness of the ordinal."""
    return (len(describe_differences(entry.request, request)), abs(entry.ordinal - ordinal))


def describe_differences(recorded: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """One short phrase per differing field; messages report their first difference."""
    phrases = []
    for field in sorted(set(recorded) | set(now)):
        before, after = recorded.get(field), now.get(field)
        if before == after:
            continue
        if field == "messages" and isinstance(before, list) and isinstance(after, list):
            phrases.append(_messages_difference(before, after))
        else:
            phrases.append(f"{field}: recorded {_short(before)}, now {_short(after)}")
    return phrases


def _messages_difference(before: list[Any], after: list[Any]) -> str:
    for index, (old, new) in enumerate(zip(before, after, strict=False)):
        if old == new:
            continue
        if isinstance(old, dict) and isinstance(new, dict):
            for part in sorted(set(old) | set(new)):
                if old.get(part) != new.get(part):
                    where = f"messages[{index}].{part}"
                    return _text_difference(where, _text(old.get(part)), _text(new.get(part)))
        return _text_difference(f"messages[{index}]", _text(old), _text(new))
    return f"messages: recorded {len(before)}, now {len(after)} (the common ones agree)"


def _text_difference(where: str, old: str, new: str) -> str:
    pairs = enumerate(zip(old, new, strict=False))
    at = next((i for i, (a, b) in pairs if a != b), min(len(old), len(new)))
    start = max(at - _SNIPPET // 2, 0)
    return (
        f"{where} differs at character {at}: recorded {old[start:at + _SNIPPET]!r}, "
        f"now {new[start:at + _SNIPPET]!r}"
    )


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 2 * _SNIPPET else text[: 2 * _SNIPPET] + "..."

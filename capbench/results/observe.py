"""Watching an episode's trace as it grows, for live views (`capbench try` and `chat`).

Strategies and the robot API append `TraceEvent`s to their traces as things happen; the
record gets them only when the episode ends. A `TraceLog` is such a trace that also hands
each event to the observer that was current when the log was made, so a caller that runs
an episode inside `observing(fn)` sees every model call, program and robot action at
once, without any strategy knowing it is watched. With no observer it is a plain list.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import SupportsIndex

from capbench.results.record import TraceEvent

TraceObserver = Callable[[TraceEvent], None]

_OBSERVER: ContextVar[TraceObserver | None] = ContextVar("capbench_trace_observer",
                                                         default=None)


class TraceLog(list[TraceEvent]):
    """A trace list that tells the observer current at its creation of each new event.

    The observer is taken at creation, so events appended later from another thread (a
    sandbox's helper) still reach it; the events it starts with are reported too.
    """

    def __init__(self, events: Iterable[TraceEvent] = ()) -> None:
        super().__init__()
        self._observer = _OBSERVER.get()
        self.extend(events)

    def append(self, event: TraceEvent) -> None:
        super().append(event)
        if self._observer is not None:
            self._observer(event)

    def extend(self, events: Iterable[TraceEvent]) -> None:
        for event in events:
            self.append(event)

    def insert(self, index: SupportsIndex, event: TraceEvent) -> None:
        super().insert(index, event)
        if self._observer is not None:
            self._observer(event)


@contextmanager
def observing(observer: TraceObserver | None) -> Iterator[None]:
    """Within this block, every new `TraceLog` reports to `observer` (None: to nobody)."""
    token = _OBSERVER.set(observer)
    try:
        yield
    finally:
        _OBSERVER.reset(token)

"""A per-model cap on concurrent requests that holds across the worker processes of a run.

The runner uses one process per worker, so a thread semaphore is not enough: each model
gets `capacity` slot files in a shared temp directory, and a request holds an exclusive
`flock` on one of them. The kernel drops a lock when its holder dies, so a killed worker
never leaks a slot.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import random
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def default_slot_dir() -> Path:
    return Path(tempfile.gettempdir()) / f"capbench-llm-slots-{os.getuid()}"


class ModelSlots:
    """At most `capacity` holders of `hold()` at once per model, machine-wide."""

    def __init__(
        self, model: str, capacity: int, directory: Path | None = None, poll_s: float = 0.02
    ) -> None:
        if capacity < 1:
            raise ValueError(f"max_concurrency must be at least 1, got {capacity}")
        digest = hashlib.sha256(model.encode()).hexdigest()[:16]
        self.directory = (directory or default_slot_dir()) / digest
        self.capacity = capacity
        self.poll_s = poll_s

    @contextmanager
    def hold(self) -> Iterator[int]:
        """Wait for a free slot and hold it for the duration of the block; yields its index."""
        self.directory.mkdir(parents=True, exist_ok=True)
        order = list(range(self.capacity))
        while True:
            random.shuffle(order)  # spread holders over the slots
            for index in order:
                fd = os.open(self.directory / f"slot-{index}.lock", os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    continue
                try:
                    yield index
                finally:
                    fcntl.flock(fd, fcntl.LOCK_UN)
                    os.close(fd)
                return
            time.sleep(self.poll_s * (0.5 + random.random()))

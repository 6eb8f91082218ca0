"""The per-model concurrency cap holds across processes."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from capbench.llm.slots import ModelSlots

HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from capbench.llm.slots import ModelSlots

    slots = ModelSlots("openai/m", capacity=int(sys.argv[2]), directory=Path(sys.argv[1]))
    with slots.hold():
        start = time.time()
        time.sleep(0.3)
        print(start, time.time())
    """
)


def most_at_once(intervals: list[tuple[float, float]]) -> int:
    events = sorted([(start, 1) for start, _ in intervals] + [(end, -1) for _, end in intervals])
    level = peak = 0
    for _, step in events:
        level += step
        peak = max(peak, level)
    return peak


@pytest.mark.parametrize("capacity", [1, 2])
def test_no_more_than_capacity_processes_hold_a_slot(tmp_path: Path, capacity: int) -> None:
    holders = [
        subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path), str(capacity)],
                         stdout=subprocess.PIPE, text=True)
        for _ in range(3)
    ]
    outputs = [holder.communicate(timeout=120)[0] for holder in holders]
    intervals = [tuple(map(float, output.split())) for output in outputs]
    assert most_at_once(intervals) <= capacity


def test_models_have_separate_slots(tmp_path: Path) -> None:
    first = ModelSlots("openai/a", capacity=1, directory=tmp_path)
    second = ModelSlots("openai/b", capacity=1, directory=tmp_path)
    with first.hold(), second.hold():  # would deadlock if they shared a slot
        pass


def test_capacity_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="max_concurrency must be at least 1"):
        ModelSlots("m", capacity=0, directory=tmp_path)

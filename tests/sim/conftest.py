"""Shared fixtures for the simulator tests: one real PyBullet env per module and scene builders."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.sim import TabletopEnv

SceneMaker = Callable[..., SceneSpec]


def _make_scene(*objects: tuple[str, str, float, float]) -> SceneSpec:
    """`("red", "block", x, y), ...` -> a SceneSpec named "<colour> <kind>"."""
    return SceneSpec(objects=tuple(
        ObjectSpec(name=f"{color} {kind}", kind=kind, color=color, x=x, y=y)  # type: ignore[arg-type]
        for color, kind, x, y in objects
    ))


@pytest.fixture(scope="module")
def env() -> Iterator[TabletopEnv]:
    with TabletopEnv(image_size=96) as sim:
        yield sim


@pytest.fixture
def make_scene() -> SceneMaker:
    return _make_scene

"""Fixtures of the `capbench try` / `chat` tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.run.sessions import SCENE


@pytest.fixture
def scene_file(tmp_path: Path) -> Path:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"objects": SCENE}), encoding="utf-8")
    return path

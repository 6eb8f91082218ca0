"""Shared helpers of the `capbench try` / `chat` tests: a fixed scene and the CLI's environment.

The fake OpenAI server lives with the LLM tests (tests/llm/fakes.py); its folder is put
on the path so that these tests start the same server rather than a copy of it.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# Four objects well apart, and a red block far from the bowls, so that "put it back" is visible.
SCENE = [
    {"name": "red block", "kind": "block", "color": "red", "x": -0.15, "y": -0.35},
    {"name": "green block", "kind": "block", "color": "green", "x": 0.15, "y": -0.35},
    {"name": "blue bowl", "kind": "bowl", "color": "blue", "x": -0.1, "y": -0.62},
    {"name": "yellow bowl", "kind": "bowl", "color": "yellow", "x": 0.12, "y": -0.6},
]


def cli_env() -> dict[str, str]:
    """This checkout first on the path, no API keys, plain wide output."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.update(PYTHONPATH=str(REPO), NO_COLOR="1", COLUMNS="200", TERM="dumb",
               LITELLM_LOCAL_MODEL_COST_MAP="True")
    return env

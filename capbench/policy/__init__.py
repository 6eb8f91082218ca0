"""Policy strategies (oracle, the random and shallow baselines, cap, cot, multi_agent) and
the contract they share.

`build_strategy(name, options, settings)` is the one way in. The names below load on first
use (PEP 562), and strategy modules on demand, so importing a module of this package
stays cheap: the code-process zygote imports `capbench.policy.zygote` and must not pay
for pydantic, the records and the task suite it never uses.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from capbench.policy.base import PolicyResult, PolicyStatus, Strategy, llm_call_event
    from capbench.policy.registry import (
        MODEL_FREE,
        STRATEGY_NAMES,
        build_strategy,
        episode_limits,
        strategy_label,
        strategy_option_fields,
        validate_options,
    )

_HOMES = {
    "PolicyResult": "capbench.policy.base",
    "PolicyStatus": "capbench.policy.base",
    "Strategy": "capbench.policy.base",
    "llm_call_event": "capbench.policy.base",
    "MODEL_FREE": "capbench.policy.registry",
    "STRATEGY_NAMES": "capbench.policy.registry",
    "build_strategy": "capbench.policy.registry",
    "episode_limits": "capbench.policy.registry",
    "strategy_label": "capbench.policy.registry",
    "strategy_option_fields": "capbench.policy.registry",
    "validate_options": "capbench.policy.registry",
}

__all__ = [
    "MODEL_FREE",
    "STRATEGY_NAMES",
    "PolicyResult",
    "PolicyStatus",
    "Strategy",
    "build_strategy",
    "episode_limits",
    "llm_call_event",
    "strategy_label",
    "strategy_option_fields",
    "validate_options",
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)

"""Policy strategies (oracle, cap, cot, multi_agent) and the contract they share.

`build_strategy(name, options, settings)` is the one way in; strategy modules load on
demand, so importing this package (e.g. for `capbench.policy.api`) stays cheap.
"""

from capbench.policy.base import PolicyResult, PolicyStatus, Strategy, llm_call_event
from capbench.policy.registry import (
    STRATEGY_NAMES,
    build_strategy,
    strategy_label,
    strategy_option_fields,
    validate_options,
)

__all__ = [
    "STRATEGY_NAMES",
    "PolicyResult",
    "PolicyStatus",
    "Strategy",
    "build_strategy",
    "llm_call_event",
    "strategy_label",
    "strategy_option_fields",
    "validate_options",
]

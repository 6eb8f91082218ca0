"""An example capbench strategy living outside capbench (capbench's docs/strategies.md)."""

from capbench_example_strategy.strategy import OneShot, OneShotOptions

__all__ = ["OneShot", "OneShotOptions"]

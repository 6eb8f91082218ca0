"""Every benchmark behind `capbench bench ...` and the fake provider it measures against
(docs/architecture.md)."""

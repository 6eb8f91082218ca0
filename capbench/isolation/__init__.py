"""The isolation boundary: the code process that runs model-written code, its zygote,
confinement, wire format, limits, the safe facades and the friendly check. It imports
only `capbench.core` (docs/architecture.md, docs/sandbox.md)."""

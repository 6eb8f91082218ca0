"""The policy layer: the robot API model code sees, the strategy contract, the language-model
program machinery and the strategies (`policy/strategies/`). `policy.registry` names every
strategy and builds it (docs/architecture.md)."""

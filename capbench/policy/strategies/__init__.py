"""The strategies: the oracle, the two chance floors (`random`, `shallow`), `cap`, `cot`
and `multi_agent` (docs/architecture.md)."""

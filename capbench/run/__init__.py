"""Running a config: the schema, the plan, one episode into one record, executors,
preflight, contamination, dry runs, progress and `try`/`chat` (docs/architecture.md)."""

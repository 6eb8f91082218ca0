"""What a run writes and how it is read back: episode records, traces, the run directory
and provenance (docs/architecture.md)."""

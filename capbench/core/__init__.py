"""The vocabulary every layer shares: errors, the tabletop's types, data files, versions,
terminal-safe text and how capbench starts a Python of its own (docs/architecture.md)."""

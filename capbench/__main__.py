"""`python -m capbench` is the `capbench` command."""

from capbench.cli import app

app(prog_name="capbench")

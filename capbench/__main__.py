"""`python -m capbench` is the `capbench` command."""

from capbench.cli import main

main()

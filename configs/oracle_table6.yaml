# The scripted oracle on CaP's 22 cells: validates the simulator and the checkers, and is
# the upper bound every strategy is measured against. No model, no key.
name: oracle_table6
strategy:
  name: oracle
tasks:
  suite: table6
  episodes_per_cell: 50
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

# The chance floor on CaP's 22 cells: the `shallow` baseline (the instruction's nouns
# without its relation); `--set strategy.name=random` runs the random one. No model, no
# key; the episodes are the oracle's and every model run's of the same seed.
name: floor_table6
strategy:
  name: shallow
tasks:
  suite: table6
  episodes_per_cell: 50
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

# The chance floor on the multi-agent paper's six Fig. 2 cells: the `shallow` baseline;
# `--set strategy.name=random` runs the random one. No model, no key.
name: floor_fig2
strategy:
  name: shallow
tasks:
  suite: fig2
  episodes_per_cell: 15
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

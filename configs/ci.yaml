# A quick end-to-end smoke run for CI: the scripted stand-in model (no key, no network)
# driving the multi-agent chain, one episode per table6 cell.
name: ci
strategy:
  name: multi_agent
llm:
  backend: scripted
  model: scripted
tasks:
  suite: table6
  episodes_per_cell: 1
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

# The default demo: no API key, no network. The multi-agent chain of "Improving LLM code
# generated policies using Multi-Agent Reasoning Frameworks" (the multi-agent paper) on
# its six Fig. 2 cells, answered from a cassette recorded from the `scripted` stand-in
# model (clearly not a real model). Then: capbench report results/demo
name: demo
strategy:
  name: multi_agent
llm:
  backend: replay
  model: scripted
  cassette: ../fixtures/demo_cassette.jsonl
tasks:
  suite: fig2
  episodes_per_cell: 5
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

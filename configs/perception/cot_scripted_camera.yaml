# Chain of thought with the scripted stand-in model (no key, no network), one episode per
# table6 cell, under camera perception: the prompt's object list and every position the
# code reads come from the top camera's detector (docs/perception.md).
name: cot_scripted_camera
strategy:
  name: cot
llm:
  backend: scripted
  model: scripted
perception: camera
tasks:
  suite: table6
  episodes_per_cell: 1
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

# The example strategy on the six Fig. 2 cells, answered offline by capbench's scripted
# stand-in (this package's own answerer of its prompt). Install the package first:
#   pip install --no-deps examples/capbench-example-strategy
# then: capbench run examples/capbench-example-strategy/one_shot.yaml
name: one_shot
strategy:
  name: one_shot          # the entry point; or "capbench_example_strategy:OneShot"
  options:
    persona: a terse robot programmer
llm:
  backend: scripted
  model: scripted
tasks:
  suite: fig2
  episodes_per_cell: 2
  seed: 0

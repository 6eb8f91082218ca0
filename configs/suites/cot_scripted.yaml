# Chain of thought with the scripted stand-in (no key, no network) on a robustness suite
# (docs/suites.md). Run it once per suite and once on table6, then report them together:
#   capbench run configs/suites/cot_scripted.yaml --set tasks.suite=table6
#   capbench run configs/suites/cot_scripted.yaml --set tasks.suite=paraphrase
#   capbench report results/suites_cot_scripted_table6 results/suites_cot_scripted_paraphrase
# The run's name follows the suite: set `name` too when you override `tasks.suite`.
name: suites_cot_scripted_paraphrase
strategy:
  name: cot
llm:
  backend: scripted
  model: scripted
tasks:
  # paraphrase, clutter, noise_5mm, noise_10mm, noise_20mm; table6 for the standard run
  suite: paraphrase
  episodes_per_cell: 2
  seed: 0
execution:
  workers: 2
  episode_time_limit_s: 120

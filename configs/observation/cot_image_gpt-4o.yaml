# Chain of thought on CaP's 22 cells, shown the top camera's picture of the table instead
# of the `objects = [...]` line (docs/observation.md). Its episodes are those of
# table6/cot_gpt-4o.yaml, so one report pairs the two per episode:
#   capbench report results/table6_cot_gpt-4o results/observation_cot_image_gpt-4o
# Needs OPENAI_API_KEY. `--dry-run` first: each call's picture counts 255 prompt tokens.
name: observation_cot_image_gpt-4o
strategy:
  name: cot
  options:
    time_limit_s: 20
llm:
  backend: litellm
  model: openai/gpt-4o
  temperature: 0.0
  max_tokens: 1024
  # The cassette keys on each picture's sha256 and keeps no image bytes.
  cassette: ../../results/cassettes/observation_cot_image_gpt-4o.jsonl
  cassette_mode: cache
observation:
  mode: image   # objects | image | both
  image_px: 512
tasks:
  suite: table6
  episodes_per_cell: 50
  seed: 0
execution:
  workers: 4
  episode_time_limit_s: 600

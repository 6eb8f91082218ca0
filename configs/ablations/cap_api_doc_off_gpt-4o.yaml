# Ablation of what cap is told: this config and cap_api_doc_on_gpt-4o.yaml differ
# only in strategy.options.api_doc (and the run name), so the difference between the
# two runs is the robot API description alone (prompts/common/robot_api.txt: the
# coordinate conventions that cot and multi_agent get by default, and CaP did not).
# Compare: capbench report results/ablation_cap_api_doc_off_gpt-4o results/ablation_cap_api_doc_on_gpt-4o
# Needs OPENAI_API_KEY.
name: ablation_cap_api_doc_off_gpt-4o
strategy:
  name: cap
  options:
    api_doc: false
    # Seconds all of an episode's model code may run together; waiting on the model
    # does not count.
    time_limit_s: 20
llm:
  backend: litellm
  model: openai/gpt-4o
  temperature: 0.0
  max_tokens: 1024
  # One cache for both: the prompts differ, so no call is answered for the other config.
  cassette: ../../results/cassettes/ablation_cap_api_doc_gpt-4o.jsonl
  cassette_mode: cache
tasks:
  suite: fig2
  episodes_per_cell: 15
  seed: 0
execution:
  workers: 4
  episode_time_limit_s: 600

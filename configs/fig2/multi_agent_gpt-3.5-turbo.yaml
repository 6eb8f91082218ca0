# The paper's multi-agent chain on gpt-3.5-turbo.
# Needs OPENAI_API_KEY. See docs/config.md for every field.
name: fig2_multi_agent_gpt-3.5-turbo
strategy:
  name: multi_agent
  options:
    # Seconds all of an episode's model code may run together (default 20);
    # time waiting on the model or the robot does not count, so a slow provider
    # needs no more. A program past it is killed and recorded as `timeout`.
    time_limit_s: 20
llm:
  backend: litellm
  model: openai/gpt-3.5-turbo
  temperature: 0.0
  max_tokens: 1024
  # Every call is cached here (git-ignored), so a repeated or resumed run pays nothing twice.
  cassette: ../../results/cassettes/fig2_multi_agent_gpt-3.5-turbo.jsonl
  cassette_mode: cache
tasks:
  suite: fig2
  episodes_per_cell: 15
  seed: 0
execution:
  # The model is the bottleneck, not the CPU: more workers than cores is fine.
  workers: 4
  # The backstop for the whole episode, every model call included (the worker is killed).
  episode_time_limit_s: 600

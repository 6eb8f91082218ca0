"""The shared fakes of the policy tests (tests/policy/fakes.py) as fixtures."""

from tests.policy.fakes import (  # noqa: F401  (fixtures)
    api_with_every_seen_object,
    episode_llm,
    fake_api,
    make_episode,
    oracle_moves,
    role_backend,
)

"""The policy tests' shared fakes (tests/policy/fakes.py) as fixtures, for every folder that
runs strategies against them (policy, isolation, standin)."""

pytest_plugins = ["tests.policy.fakes"]

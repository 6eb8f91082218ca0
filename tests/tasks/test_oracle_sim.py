"""The oracle in the PyBullet simulator: a few episodes of every table6 cell must succeed.

The full proof (50 episodes per cell, >= 49/50 each) is a sweep recorded in the report;
this keeps CI honest about the same path, through the sandbox.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from capbench.isolation.check import execute
from capbench.policy.api import RobotAPI
from capbench.sim import TabletopEnv
from capbench.tasks import SUITES, build_episodes, get_template

EPISODES_PER_CELL = 3


@pytest.fixture(scope="module")
def env() -> Iterator[TabletopEnv]:
    environment = TabletopEnv()
    yield environment
    environment.close()


@pytest.mark.slow
@pytest.mark.parametrize("cell", SUITES["table6"], ids=lambda c: f"{c.split}/{c.template}")
def test_oracle_succeeds_in_sim(env, cell):
    for episode in build_episodes("table6", 0, EPISODES_PER_CELL, [cell]):
        env.reset(episode.scene)
        api = RobotAPI(env)
        template = get_template(episode.template)
        run = execute(template.program(episode.attributes), api.namespace())
        assert run.status == "completed", f"{episode.id}: {run.error}"
        result = template.check(episode, env.state())
        failed_actions = [a.reason for a in api.action_log if not a.ok]
        assert result.success, f"{episode.id}: {result.reason}; failed actions: {failed_actions}"
        assert result.disturbed == (), f"{episode.id} disturbed {result.disturbed}"

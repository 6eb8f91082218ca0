"""Perception noise (the noise suites, docs/suites.md): every position the robot API reports
is off by a seeded offset, which no asking again removes and which the oracle cannot
sidestep; the checker still judges ground truth."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.isolation.check import execute
from capbench.policy.api import RobotAPI
from capbench.sim import TabletopEnv
from capbench.tasks import Cell, build_episode, get_template
from capbench.tasks.suites import PerceptionNoise

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", -0.1, -0.4),
    ObjectSpec("blue block", "block", "blue", 0.12, -0.62),
    ObjectSpec("green bowl", "bowl", "green", 0.1, -0.4),
))


@pytest.fixture(scope="module")
def sim() -> Iterator[TabletopEnv]:
    with TabletopEnv(image_size=32) as env:
        yield env


def test_offsets_are_seeded_gaussian_of_the_set_sigma() -> None:
    noise = PerceptionNoise(0.01, seed=1234)
    np.testing.assert_array_equal(noise.offset(0, 0), PerceptionNoise(0.01, 1234).offset(0, 0))
    assert not np.allclose(noise.offset(0, 0), noise.offset(1, 0))
    assert not np.allclose(noise.offset(0, 0), noise.offset(0, 1))
    assert not np.allclose(noise.offset(0, 0), PerceptionNoise(0.01, 1235).offset(0, 0))
    draws = np.array([PerceptionNoise(0.01, seed).offset(0, 0) for seed in range(4000)])
    assert abs(draws.mean()) < 0.0006
    assert draws.std(axis=0) == pytest.approx([0.01, 0.01], rel=0.05)


def test_every_position_the_code_reads_carries_the_noise(sim: TabletopEnv) -> None:
    sim.reset(SCENE)
    exact = RobotAPI(sim)
    noise = PerceptionNoise(0.02, seed=7)
    noisy = RobotAPI(sim, noise=noise)
    for index, name in enumerate(SCENE.names()):
        truth = exact.get_obj_pos(name)
        np.testing.assert_allclose(noisy.get_obj_pos(name), truth + noise.offset(index, 0))
        assert np.linalg.norm(noisy.get_obj_pos(name) - truth) > 1e-4
        # asking again (or averaging many asks) gives the same error back
        np.testing.assert_array_equal(noisy.get_obj_pos(name), noisy.get_obj_pos(name))
        # the bounding box moves with the position: no exact centre to read off it
        box, true_box = noisy.get_bbox(name), exact.get_bbox(name)
        np.testing.assert_allclose(box - true_box, np.r_[noise.offset(index, 0), 0.0,
                                                        noise.offset(index, 0), 0.0])
        np.testing.assert_allclose((box[:2] + box[3:5]) / 2, noisy.get_obj_pos(name),
                                   atol=2e-3)


def test_a_robot_action_draws_the_error_anew(sim: TabletopEnv) -> None:
    sim.reset(SCENE)
    noise = PerceptionNoise(0.02, seed=7)
    api = RobotAPI(sim, noise=noise)
    before = api.get_obj_pos("blue block") - RobotAPI(sim).get_obj_pos("blue block")
    api.put_first_on_second("red block", "green bowl")
    after = api.get_obj_pos("blue block") - RobotAPI(sim).get_obj_pos("blue block")
    np.testing.assert_allclose(before, noise.offset(1, 0), atol=1e-4)
    np.testing.assert_allclose(after, noise.offset(1, 1), atol=1e-4)


def test_the_oracle_places_by_what_it_perceives(sim: TabletopEnv) -> None:
    """A program that computes a point from `get_obj_pos` (the oracle's "a lot to the left
    of the bowl") lands off by exactly the bowl's perception error: nothing lets it read
    ground truth instead."""
    cell = Cell("unseen_attributes_unseen_instructions", "magnitude_direction_of_bowl")
    episode = build_episode("noise_20mm", 0, cell, 0)
    template = get_template(episode.template)
    program = template.program(episode.attributes)
    bowl = episode.attributes["bowl"]
    ends = {}
    for sigma in (0.0, 0.03):
        sim.reset(episode.scene)
        noise = PerceptionNoise(sigma, episode.seed) if sigma else None
        api = RobotAPI(sim, noise=noise)
        assert execute(program, api.namespace()).status == "completed"
        ends[sigma] = np.array(sim.state().pose(episode.attributes["block"]).position[:2])
    offset = PerceptionNoise(0.03, episode.seed).offset(episode.scene.names().index(bowl), 0)
    assert np.linalg.norm(offset) > 0.01
    np.testing.assert_allclose(ends[0.03] - ends[0.0], offset, atol=0.004)


def test_the_runner_gives_a_noise_episode_its_noise() -> None:
    """Through `EpisodeRunner`, the robot API of a noise-suite episode reports positions off
    ground truth by the episode's offsets, and a table6 episode's exactly."""
    from capbench.policy.base import PolicyResult
    from capbench.run.config import parse_config
    from capbench.run.episode import EpisodeRunner

    seen: list[np.ndarray] = []

    class Probe:
        name = "oracle"

        def run(self, brief, api, llm) -> PolicyResult:  # type: ignore[no-untyped-def]
            name = brief.objects[0]
            truth = np.array(api.env.state().pose(name).position[:2])
            seen.append(api.get_obj_pos(name) - truth)
            return PolicyResult(status="completed", code=None, error=None, trace=[])

    cell = Cell("seen_attributes_seen_instructions", "pick_place")
    config = parse_config({"name": "probe", "strategy": {"name": "oracle"},
                           "tasks": {"suite": "noise_10mm", "episodes_per_cell": 1}})
    runner = EpisodeRunner(config, worker="test", strategy=Probe())  # type: ignore[arg-type]
    try:
        for suite in ("table6", "noise_10mm"):
            record = runner.run(build_episode(suite, 0, cell, 0))
            assert record.suite == suite
    finally:
        runner.close()
    episode = build_episode("noise_10mm", 0, cell, 0)
    np.testing.assert_array_equal(seen[0], [0.0, 0.0])  # table6: exact
    np.testing.assert_allclose(seen[1], PerceptionNoise(0.01, episode.seed).offset(0, 0),
                               atol=1e-9)

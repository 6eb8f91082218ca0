"""The camera's detector on real renders: names in the scene's vocabulary, blocks told from
bowls, positions within millimetres, and misses where the camera cannot see."""

from __future__ import annotations

import io

import numpy as np
import pybullet as pb
import pytest
from PIL import Image

from capbench.core.scene import COLORS, ObjectPose, SceneState
from capbench.sim import TabletopEnv
from capbench.sim.camera import back_project, project, render_rgbd, top_view_png
from capbench.sim.perception import PERCEPTION_SIZE, detect, look, score
from capbench.tasks import build_episode, suite_cells


def moved(state: SceneState, name: str, position: tuple[float, float, float]) -> SceneState:
    return SceneState(objects=tuple(
        ObjectPose(p.name, p.kind, position, p.orientation) if p.name == name else p
        for p in state.objects))


def test_back_projection_inverts_the_projection_onto_what_the_camera_sees(env, make_scene):
    env.reset(make_scene(("red", "block", 0.1, -0.4)))
    _, depth = render_rgbd(env.client, "top", PERCEPTION_SIZE)
    points = back_project("top", depth)
    # the table is at z = 0 wherever no object is, and the block's top at 4 cm
    assert abs(float(np.median(points[..., 2]))) < 1e-4
    column, row = project("top", PERCEPTION_SIZE, np.array([[0.1, -0.4, 0.04]]))[0]
    np.testing.assert_allclose(points[int(row), int(column)], (0.1, -0.4, 0.04), atol=3e-3)


def test_every_colour_of_both_kinds_is_named_as_the_scene_names_it(env, make_scene):
    colors = list(COLORS)
    for first in (0, 5):  # five blocks and five bowls at a time: the table holds no more
        chosen = colors[first:first + 5]
        scene = make_scene(*[(c, "block", -0.2 + 0.1 * i, -0.3) for i, c in enumerate(chosen)],
                           *[(c, "bowl", -0.2 + 0.1 * i, -0.55 - 0.1 * (i % 2))
                             for i, c in enumerate(chosen[:3])])
        env.reset(scene)
        found = {d.name: d for d in look(env.client)}
        assert sorted(found) == sorted(scene.names())
        for pose in env.state().objects:
            seen = found[pose.name]
            assert seen.kind == pose.kind
            assert np.hypot(seen.position[0] - pose.position[0],
                            seen.position[1] - pose.position[1]) < 0.004


def test_a_block_in_the_bowl_of_its_own_colour_is_told_from_the_bowl(env, make_scene):
    env.reset(make_scene(("red", "block", 0.1, -0.4), ("red", "bowl", -0.1, -0.55)))
    env.set_state(moved(env.state(), "red block", (-0.1, -0.55, 0.026)))
    found = {d.name: d for d in look(env.client)}
    assert set(found) == {"red block", "red bowl"}
    block, bowl = found["red block"], found["red bowl"]
    assert np.hypot(block.position[0] + 0.1, block.position[1] + 0.55) < 0.004
    assert np.hypot(bowl.position[0] + 0.1, bowl.position[1] + 0.55) < 0.006
    assert block.high[2] == pytest.approx(0.046, abs=0.003)  # its top, above the bowl floor


def test_a_block_under_another_is_missing_and_the_score_says_so(env, make_scene):
    env.reset(make_scene(("red", "block", 0.1, -0.4), ("blue", "block", -0.1, -0.4)))
    state = moved(env.state(), "blue block", (0.1, -0.4, 0.06))
    env.set_state(state)
    found = look(env.client)
    assert [d.name for d in found] == ["blue block"]
    assert found[0].position[2] == pytest.approx(0.06, abs=0.003)  # the top of the tower
    scores = score(found, env.state())
    assert (scores["block"].objects, scores["block"].missed) == (2, 1)
    assert scores["block"].false_detections == 0 and len(scores["block"].errors_mm) == 1


def test_a_detection_far_from_its_namesake_is_false_and_the_object_missed(env, make_scene):
    env.reset(make_scene(("red", "block", 0.1, -0.4)))
    found = look(env.client)
    scores = score(found, moved(env.state(), "red block", (-0.1, -0.4, 0.02)))
    assert (scores["block"].missed, scores["block"].false_detections) == (1, 1)
    assert scores["block"].errors_mm == []


def test_the_empty_table_holds_nothing(env, make_scene):
    env.reset(make_scene())
    assert look(env.client) == ()


def test_the_detector_reads_only_pixels_not_the_scene(env, make_scene):
    """The same image gives the same detections whatever the simulator holds after it."""
    env.reset(make_scene(("green", "block", 0.0, -0.5), ("yellow", "bowl", 0.15, -0.4)))
    rgb, depth = render_rgbd(env.client, "top", PERCEPTION_SIZE)
    points = back_project("top", depth)
    before = detect(rgb, points)
    env.reset(make_scene(("pink", "block", -0.15, -0.6)))
    assert detect(rgb, points) == before
    blank = np.zeros_like(rgb)
    assert detect(blank, points) == ()  # no colour, nothing: depth alone names nothing


def test_table6_first_views_are_found_within_a_few_millimetres():
    with TabletopEnv(image_size=32) as sim:
        errors = []
        for cell in suite_cells("table6"):
            episode = build_episode("table6", 0, cell, 0)
            sim.reset(episode.scene)
            for kind, result in score(look(sim.client), sim.state()).items():
                assert (result.missed, result.false_detections) == (0, 0), (episode.id, kind)
                errors += result.errors_mm
    assert max(errors) < 4.0 and 0 < float(np.median(errors)) < 2.0


def test_the_top_view_png_decodes_to_the_render(env, make_scene):
    env.reset(make_scene(("orange", "block", 0.0, -0.5)))
    png = top_view_png(env.client, 64)
    assert png.startswith(b"\x89PNG")
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    rgb, _ = render_rgbd(env.client, "top", 64)
    np.testing.assert_array_equal(image, rgb)


def test_rendering_does_not_step_the_simulation(env, make_scene):
    env.reset(make_scene(("cyan", "block", 0.0, -0.5)))
    steps, before = env.sim_steps, pb.getBasePositionAndOrientation(1, physicsClientId=env.client)
    look(env.client)
    assert env.sim_steps == steps
    assert pb.getBasePositionAndOrientation(1, physicsClientId=env.client) == before

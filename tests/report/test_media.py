"""Pictures for people: labels beside objects, the instruction's places marked, the arm shown."""

from __future__ import annotations

import numpy as np
import pytest

from capbench.core.scene import ObjectSpec, SceneSpec
from capbench.report.media import PLACE_RADIUS_M, PLACES, mentions, picture

SCENE = SceneSpec(objects=(
    ObjectSpec("red block", "block", "red", 0.1, -0.4),
    ObjectSpec("blue block", "block", "blue", -0.1, -0.55),
    ObjectSpec("green bowl", "bowl", "green", 0.12, -0.62),
))
SIZE = 480
WHITE = np.array([255, 255, 255])
ACCENT = np.array([214, 39, 40])


def test_mentions_finds_the_named_objects_and_places_in_order() -> None:
    found = mentions("Pick up the blue block and place it on the green bowl", SCENE)
    assert found.objects == ("blue block", "green bowl") and found.places == ()
    found = mentions("Put all the blocks on the top side", SCENE)
    assert found.objects == () and found.places == ("top side",)
    found = mentions("Pick up the red block and place it on the bottom left corner", SCENE)
    assert found.objects == ("red block",) and found.places == ("bottom left corner",)
    # "red blocks" is not the red block's name, and "left" alone is no place.
    assert mentions("Stack the red blocks on the left", SCENE) == mentions("", SCENE)


@pytest.fixture(scope="module")
def env():  # type: ignore[no-untyped-def]
    from capbench.sim import TabletopEnv

    with TabletopEnv(image_size=SIZE) as tabletop:
        tabletop.reset(SCENE)
        yield tabletop


def _near(image: np.ndarray, color: np.ndarray, box: tuple[int, int, int, int]) -> int:
    left, top, right, bottom = box
    patch = image[top:bottom, left:right].astype(int)
    return int((np.abs(patch - color).sum(axis=2) < 30).sum())


def test_a_picture_is_the_top_view_beside_the_front_view_with_the_arm(env) -> None:  # type: ignore[no-untyped-def]
    image = picture(env)
    assert image.shape == (SIZE, 2 * SIZE + SIZE // 60, 3)
    top, front = image[:, :SIZE], image[:, -SIZE:]
    raw_top = env.render("top")
    assert np.abs(top.astype(int) - raw_top).mean() < 20  # the top view, annotated
    # The arm is grey-black and hangs into the front view's upper part; the top view clips it.
    dark = (front[SIZE // 16: SIZE // 3].astype(int).sum(axis=2) < 150).sum()  # below the title
    assert dark > 1000 and (raw_top.astype(int).sum(axis=2) < 150).sum() == 0


def test_each_object_has_a_label_box_beside_it(env) -> None:  # type: ignore[no-untyped-def]
    from capbench.sim.camera import project

    image = picture(env)[:, :SIZE]
    raw = env.render("top")
    for obj in SCENE.objects:
        u, v = project("top", SIZE, np.array([[obj.x, obj.y, 0.04]]))[0].astype(int)
        right = (u + 8, v - 12, min(SIZE, u + 140), v + 12)
        assert _near(raw, WHITE, right) == 0, "the raw render has no white here"
        assert _near(image, WHITE, right) > 300, f"no label beside the {obj.name}"


def test_the_instructions_target_place_is_marked_and_nothing_else(env) -> None:  # type: ignore[no-untyped-def]
    from capbench.sim.camera import project

    plain = picture(env, "Stack all the blocks")[:, :SIZE]
    marked = picture(env, "Pick up the red block and place it on the top left corner")[:, :SIZE]
    assert _near(plain, ACCENT, (0, 0, SIZE, SIZE)) == 0
    u, v = project("top", SIZE, np.array([[*PLACES["top left corner"], 0.0]]))[0].astype(int)
    reach = int(PLACE_RADIUS_M / 0.69 * SIZE) + 6
    ring = _near(marked, ACCENT, (max(0, u - reach), max(0, v - reach), u + reach, v + reach))
    assert ring > 200
    elsewhere = picture(env, "Pick up the red block and place it on the bottom right corner")
    assert _near(elsewhere[:, :SIZE], ACCENT, (max(0, u - reach), max(0, v - reach),
                                               u + reach, v + reach)) == 0


def test_the_front_view_sees_every_named_corner() -> None:
    from capbench.core.scene import CORNERS
    from capbench.sim.camera import project

    pixels = project("front", SIZE, np.array([[x, y, 0.02] for x, y in CORNERS.values()]))
    assert ((pixels > 10) & (pixels < SIZE - 10)).all(), pixels

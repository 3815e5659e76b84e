"""The chapter-6 event map (envs/vision.py, models.md §5.1): ray coverage worked by hand, and the JAX map
against MuJoCo's renderer of the same scene (lit minus unlit sphere, down-sampled): IoU ≥ 0.8 for every
sphere of chapter 6's layout (layout B), with the eye's neck angles of icub_eye.VISION_NECK_DEG."""

import mujoco
import numpy as np
import pytest

from imjax.envs import icub_reach, vision
from imjax.robots import icub_arms, icub_eye

LIT_RGBA = (0.1, 1.0, 0.1, 1.0)  # a lit sphere turns green (§5.1)
CHANGED = 8  # a pixel changed: some channel differs by more than this (of 255), above the renderer's noise


def test_a_sphere_straight_ahead_covers_a_centred_disk():
    """Camera at the origin looking along −z (identity orientation); a sphere of radius 0.1 at depth 1
    subtends atan(0.1 / √(1 − 0.01)) = 5.74°: a disk of radius f tan(5.74°) = 21.9 image pixels."""
    cam = vision.Camera(np.zeros(3), np.eye(3))
    rays = vision.pixel_rays(cam)
    mask = np.asarray(vision.covered(cam, np.array([[0.0, 0.0, -1.0]]), 0.1, rays))[0]
    f = (240 / 2) / np.tan(np.radians(icub_arms.EYE_FOVY_DEG) / 2)
    r = f * 0.1 / np.sqrt(1 - 0.01)
    assert abs(mask.sum() - np.pi * r * r) < 2 * np.pi * r  # the disk's area, to a pixel ring
    assert mask[120, 160] and mask[120, 160 + int(r) - 1] and not mask[120, 160 + int(r) + 2]
    behind = np.asarray(vision.covered(cam, np.array([[0.0, 0.0, 1.0]]), 0.1, rays))
    assert not behind.any()  # behind the eye: nothing
    both = np.asarray(vision.covered(cam, np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -2.0]]), 0.1, rays))
    assert both[0].sum() == mask.sum() and both[1].sum() < mask.sum() / 4 + 1  # the near one hides most of the far
    m = np.asarray(vision.downsample(mask[None]))[0]
    assert m.shape == vision.MAP_SHAPE and m[30, 40] and abs(m.sum() - mask.sum() / 16) < 2 * np.pi * r / 4
    half = np.zeros((240, 320), bool)
    half[:2, :4] = True  # 8 of the first block's 16 pixels: set; 7 of the next block's: not
    half[:2, 4:7], half[2, 4] = True, True
    assert np.asarray(vision.downsample(half[None]))[0, 0, :2].tolist() == [True, False]


def _render(scene, data, h, w):
    with mujoco.Renderer(scene, h, w) as r:
        r.update_scene(data, camera="right_eye")
        return r.render().astype(int)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_the_jax_map_agrees_with_mujocos_render():
    from imjax.analysis import ch5_render

    centres, radius = np.asarray(icub_reach.CALIBRATED_SPHERE_CENTRES), icub_reach.SPHERE_RADIUS
    scene = icub_eye.with_neck(ch5_render.scene_model(centres, radius), **icub_eye.VISION_NECK_DEG)
    data = mujoco.MjData(scene)
    mujoco.mj_forward(scene, data)
    w, h = vision.IMAGE
    try:
        unlit = _render(scene, data, h, w)
    except Exception as e:  # no OpenGL context on this machine
        pytest.skip(f"MuJoCo's renderer is not available here: {e}")
    pos, rot = icub_eye.eye_pose(scene)
    maps = np.asarray(vision.sphere_maps(vision.Camera(pos, rot), centres, radius))
    for k in range(len(centres)):
        geom = scene.geom(f"sphere_{k + 1}")
        before = geom.rgba.copy()
        geom.rgba[:] = LIT_RGBA
        lit = _render(scene, data, h, w)
        geom.rgba[:] = before
        changed = np.abs(lit - unlit).max(axis=-1) > CHANGED
        rendered = np.asarray(vision.downsample(changed[None]))[0]  # the map's own block rule on the render
        score = iou(rendered, maps[k])
        assert rendered.sum() > 20 and score >= 0.8, (k, int(rendered.sum()), int(maps[k].sum()), score)
        ev = np.asarray(vision.event_map(maps, np.arange(len(centres)) == k))
        np.testing.assert_array_equal(ev, maps[k].astype(np.float32))  # only the sphere that lit up


def test_chapter_6s_sphere_maps_are_large_and_barely_overlap():
    """With every sphere of chapter 6's layout present (one hides what lies behind it), each event map covers
    over 100 of the 80 × 60 pixels and no two share a pixel (docs/decisions.md, chapter 6)."""
    from imjax.systems import grail

    maps = grail.eye_maps(icub_reach.CALIBRATED_SPHERE_CENTRES, icub_reach.SPHERE_RADIUS)
    sizes = maps.sum(axis=(1, 2))
    assert (sizes > 100).all(), sizes
    for i in range(len(maps)):
        for j in range(i + 1, len(maps)):
            assert not (maps[i] & maps[j]).any(), (i, j)

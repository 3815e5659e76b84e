"""The right-eye camera (robots/icub_eye.py): the locked neck joints turned as icub-models turns them, the
pinhole projection against MuJoCo's renderer, and the neck angles the rule picks for the sphere layouts."""

import mujoco
import numpy as np
import pytest

from imjax.envs import icub_reach
from imjax.robots import icub_arms, icub_eye


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(icub_arms.ASSET))


def test_a_fixed_neck_turns_the_head_as_the_full_models_joints_do(model):
    full = icub_arms.full_spec().compile()
    data = mujoco.MjData(full)
    for joint, degrees in (("neck_pitch", -23.0), ("neck_yaw", 7.0)):
        data.qpos[full.jnt_qposadr[full.joint(joint).id]] = np.radians(degrees)
    mujoco.mj_kinematics(full, data)
    turned = icub_eye.with_neck(model, pitch=-23.0, yaw=7.0)
    ours = mujoco.MjData(turned)
    mujoco.mj_kinematics(turned, ours)
    head_full, head = full.body("head").id, turned.body("head").id
    np.testing.assert_allclose(ours.xpos[head], data.xpos[head_full], atol=1e-9)
    np.testing.assert_allclose(ours.xmat[head], data.xmat[head_full], atol=1e-9)
    with pytest.raises(ValueError, match="neck pitch -41"):
        icub_eye.with_neck(model, pitch=-41.0)


def test_the_pinhole_projection_puts_a_sphere_where_the_renderer_draws_it(model):
    """A small red sphere at several points of the view: the pixel at its projected centre is red in
    MuJoCo's render of the eye camera (black background elsewhere)."""
    from imjax.analysis import ch5_render

    pos, rot = icub_eye.eye_pose(icub_eye.with_neck(model, **icub_eye.VISION_NECK_DEG))
    points = [(-0.30, 0.0, 0.22), (-0.25, 0.08, 0.26), (-0.28, -0.06, 0.15), (-0.35, 0.02, 0.10)]
    w, h = icub_arms.EYE_RESOLUTION
    for p in points:
        scene = icub_eye.with_neck(ch5_render.scene_model([p], radius=0.01), **icub_eye.VISION_NECK_DEG)
        data = mujoco.MjData(scene)
        mujoco.mj_forward(scene, data)
        try:
            with mujoco.Renderer(scene, h, w) as r:
                r.update_scene(data, camera="right_eye")
                image = r.render()
        except Exception as e:  # no OpenGL context on this machine
            pytest.skip(f"MuJoCo's renderer is not available here: {e}")
        (u, v), = icub_eye.project(pos, rot, np.array([p]))[0]
        red = image[int(v), int(u)]
        assert 0 <= u < w and 0 <= v < h and red[0] > 100 and red[0] > 2 * max(red[1], red[2]), (p, u, v, red)


def test_the_rule_picks_the_committed_neck_angles_and_chapter_6s_spheres_are_whole_in_view(model):
    """choose_neck over chapter 6's layout (layout B, icub_reach.CALIBRATED_SPHERE_CENTRES) gives
    VISION_NECK_DEG, every sphere whole and over 20 pixels from the edges; there every centre of the symmetric
    layout is in the image too."""
    angles, margin = icub_eye.choose_neck(model, [icub_reach.CALIBRATED_SPHERE_CENTRES], icub_reach.SPHERE_RADIUS,
                                          yaws=np.arange(-20.0, 21.0, 2.0))
    assert angles == icub_eye.VISION_NECK_DEG
    assert margin > 20.0
    pos, rot = icub_eye.eye_pose(icub_eye.with_neck(model, **angles))
    (uv, depth) = icub_eye.project(pos, rot, np.asarray(icub_reach.SPHERE_CENTRES))
    w, h = icub_arms.EYE_RESOLUTION
    assert (depth > 0).all() and ((uv > 0) & (uv < [w, h])).all()


def test_no_neck_angle_shows_the_symmetric_layout_whole(model):
    """The symmetric layout spans more than the eye's 57° vertical field: the best neck angles cut a sphere
    by under 3 pixels (docs/decisions.md, issue 16), so chapter 6 uses layout B."""
    _, margin = icub_eye.choose_neck(model, [icub_reach.SPHERE_CENTRES], icub_reach.SPHERE_RADIUS,
                                     yaws=np.arange(-20.0, 21.0, 2.0))
    assert -3.0 < margin < 0.0

"""The reduced iCub model (models.md §4.1): regenerated = committed, equal to the URDF, MJX = MuJoCo."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from imjax.robots import icub_arms


@pytest.fixture(scope="module")
def reduced():
    return icub_arms.load_model()


@pytest.fixture(scope="module")
def full_with_tips():
    """The whole URDF model (meshes, all joints) with a site at each derived fingertip."""
    spec = icub_arms.full_spec()
    plain = spec.compile()
    for s in icub_arms.SIDES:
        spec.body(f"{s}_hand").add_site(name=f"{s}_tip", pos=icub_arms.fingertip_offset(plain, f"{s}_hand"))
    return spec.compile()


def _random_arm_angles(model, n, seed):
    rng = np.random.default_rng(seed)
    return {j: rng.uniform(*model.joint(j).range, size=n) for j in icub_arms.joint_names()}


def test_regenerating_gives_the_committed_file():
    assert icub_arms.build_xml() == icub_arms.ASSET.read_text()


def test_structure(reduced):
    names = [reduced.joint(i).name for i in range(reduced.njnt)]
    assert names == icub_arms.joint_names()
    assert reduced.nu == 8 and reduced.nmesh == 0
    assert np.all(reduced.opt.gravity == 0.0)
    assert reduced.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    cam = mujoco.mj_name2id(reduced, mujoco.mjtObj.mjOBJ_CAMERA, "right_eye")
    assert reduced.cam_fovy[cam] == pytest.approx(57.0) and list(reduced.cam_resolution[cam]) == [320, 240]
    data = mujoco.MjData(reduced)
    mujoco.mj_forward(reduced, data)
    np.testing.assert_allclose(data.cam("right_eye").xpos, icub_arms.EYE_POSITION_ROOT, atol=1e-12)
    # looking forward (-x, the robot's front), image up = +z
    np.testing.assert_allclose(-data.cam("right_eye").xmat.reshape(3, 3)[:, 2], [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(data.cam("right_eye").xmat.reshape(3, 3)[:, 1], [0, 0, 1], atol=1e-9)


def test_joint_ranges_are_the_urdf_ones(reduced, full_with_tips):
    for j in icub_arms.joint_names():
        np.testing.assert_array_equal(reduced.joint(j).range, full_with_tips.joint(j).range)
        np.testing.assert_array_equal(reduced.jnt_axis[reduced.joint(j).id],
                                      full_with_tips.jnt_axis[full_with_tips.joint(j).id])
    deg = {j: np.degrees(reduced.joint(f"r_{j}").range).round(1).tolist() for j in icub_arms.ARM_JOINTS}
    assert deg == {"shoulder_pitch": [-95.5, 10.0], "shoulder_roll": [0.0, 160.8], "shoulder_yaw": [-37.0, 80.0],
                   "elbow": [15.0, 106.0]}  # the facts of models.md §4.1


def test_fingertip_is_the_index_about_15_cm_from_the_wrist(full_with_tips):
    for s in icub_arms.SIDES:
        tip = icub_arms.fingertip_offset(full_with_tips, f"{s}_hand")
        assert 0.145 < np.linalg.norm(tip) < 0.155


def test_fingertips_equal_the_full_urdf_model(reduced, full_with_tips):
    angles = _random_arm_angles(reduced, 100, 0)
    dr, df = mujoco.MjData(reduced), mujoco.MjData(full_with_tips)
    worst = 0.0
    for i in range(100):
        for j, q in angles.items():
            dr.qpos[reduced.joint(j).qposadr[0]] = q[i]
            df.qpos[full_with_tips.joint(j).qposadr[0]] = q[i]  # every other joint (wrists too) stays at 0
        mujoco.mj_kinematics(reduced, dr)
        mujoco.mj_kinematics(full_with_tips, df)
        for s in icub_arms.SIDES:
            worst = max(worst, np.abs(dr.site(f"{s}_index_tip").xpos - df.site(f"{s}_tip").xpos).max())
    assert worst < 1e-6


def test_fused_static_bodies_keep_the_kinematics(reduced):
    fused = icub_arms.load_model(fuse_static=True)
    depth = [0] * fused.nbody
    for b in range(1, fused.nbody):
        depth[b] = depth[fused.body_parentid[b]] + 1
    assert max(depth) == 4 and fused.njnt == reduced.njnt and fused.nsite == 2 and fused.ncam == 1
    np.testing.assert_array_equal(fused.jnt_range, reduced.jnt_range)
    angles = _random_arm_angles(reduced, 50, 2)
    a, b = mujoco.MjData(reduced), mujoco.MjData(fused)
    for i in range(50):
        a.qpos[:] = b.qpos[:] = [angles[j][i] for j in icub_arms.joint_names()]
        mujoco.mj_kinematics(reduced, a)
        mujoco.mj_kinematics(fused, b)
        np.testing.assert_allclose(b.site_xpos, a.site_xpos, atol=1e-12)
        np.testing.assert_allclose(b.cam_xpos, a.cam_xpos, atol=1e-12)
        np.testing.assert_allclose(b.cam_xmat, a.cam_xmat, atol=1e-12)


@pytest.mark.parametrize("fuse_static", [False, True])
def test_mjx_kinematics_equals_mujoco(fuse_static):
    reduced = icub_arms.load_model(fuse_static=fuse_static)
    mx = mjx.put_model(reduced)
    angles = _random_arm_angles(reduced, 32, 1)
    qpos = np.stack([angles[j] for j in icub_arms.joint_names()], axis=1)

    def sites(q):
        return mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=q)).site_xpos

    out = np.asarray(jax.jit(jax.vmap(sites))(jnp.asarray(qpos, jnp.float32)))
    data = mujoco.MjData(reduced)
    for i in range(len(qpos)):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(reduced, data)
        np.testing.assert_allclose(out[i], data.site_xpos, atol=1e-5)
    assert math.isfinite(out.sum())

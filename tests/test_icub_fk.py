"""The closed-form forward kinematics of the two arms (robots/icub_fk.py) against MuJoCo's mj_kinematics and
MJX's kinematics on the same model, at random configurations within the joint limits: within 1e-6 m."""

import jax
import mujoco
import numpy as np
import pytest

from imjax.envs import icub_reach
from imjax.robots import icub_arms, icub_fk


@pytest.mark.parametrize("fused", [True, False])
def test_the_closed_form_fingertips_equal_mujoco_and_mjx(fused):
    """The engine's model (static bodies fused) and the model as committed, whose static bodies are kept."""
    model = icub_arms.load_model(fuse_static=fused)
    sites = tuple(f"{s}_index_tip" for s in icub_arms.SIDES)
    fk = icub_fk.ClosedFormFK(model, sites)
    rng = np.random.default_rng(0)
    q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1], (64, model.nq)).astype(np.float32)
    closed = np.asarray(jax.jit(jax.vmap(fk.fingertips))(q))
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites]
    reference = []
    for x in q:
        data.qpos[:] = x
        mujoco.mj_kinematics(model, data)
        reference.append(data.site_xpos[ids].copy())
    np.testing.assert_allclose(closed, np.asarray(reference), atol=1e-6, rtol=0)
    world = icub_reach.ICubReach(model=model)
    mjx_tips = np.asarray(jax.jit(jax.vmap(world.fingertips))(q))
    np.testing.assert_allclose(closed, mjx_tips, atol=1e-6, rtol=0)
    assert np.ptp(closed[:, 0, 0]) > 0.1  # the configurations move the fingertip about


def test_a_site_the_model_lacks_is_refused():
    with pytest.raises(ValueError, match="no site 'nose'"):
        icub_fk.chain_of(icub_arms.load_model(fuse_static=True), "nose")

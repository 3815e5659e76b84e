import jax
import jax.numpy as jnp
import numpy as np

from imjax.envs import arm2d
from imjax.experiments import ch4, ch4_calibration


def test_forward_kinematics_known_points():
    np.testing.assert_allclose(arm2d.hand_position(jnp.array([90.0, 0.0])), [0.0, 8.0], atol=1e-5)
    np.testing.assert_allclose(arm2d.hand_position(jnp.array([0.0, 90.0])), [4.0, 4.0], atol=1e-5)
    np.testing.assert_allclose(arm2d.hand_position(jnp.array([180.0, 90.0])), [-4.0, -4.0], atol=1e-5)


def test_move_clips_to_limits():
    np.testing.assert_allclose(arm2d.move(jnp.array([170.0, 5.0]), jnp.array([25.0, -25.0])), [180.0, 0.0])
    np.testing.assert_allclose(arm2d.command_to_delta(jnp.array([0.0, 0.5, 1.0]), 25.0), [-25.0, 0.0, 25.0])


def test_random_start_never_touches():
    centre = jnp.array([0.0, 8.0])
    qs = jax.vmap(lambda k: arm2d.random_start(k, centre, 1.0))(jax.random.split(jax.random.key(1), 2000))
    assert not bool(jnp.any(arm2d.touches(qs, centre, 1.0)))
    assert float(qs.min()) >= 0.0 and float(qs.max()) <= 180.0


def test_default_layout_learnable_reachable_others_not():
    cfg = ch4.Ch4Config()
    for i, (x, y) in enumerate(cfg.world.object_centres):
        reach = ch4_calibration.reachable(x, y)
        assert reach == (i in cfg.world.learnable_tasks), (i, x, y)
        if not reach:  # the whole disc is out of reach
            assert np.hypot(x, y) > 8 + cfg.world.object_radius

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


def test_default_layout_learnable_touchable_others_not():
    """Every learnable object can be touched within the joint limits; the impossible ones cannot."""
    cfg = ch4.Ch4Config()
    a, b = np.meshgrid(np.linspace(0, 180, 721), np.linspace(0, 180, 721))
    q = jnp.asarray(np.stack([a.ravel(), b.ravel()], axis=1), jnp.float32)
    for i, centre in enumerate(cfg.world.object_centres):
        touchable = bool(jnp.any(arm2d.touches(q, jnp.asarray(centre), cfg.world.object_radius)))
        assert touchable == (i in cfg.world.learnable_tasks), (i, centre)
        if i not in cfg.world.learnable_tasks:
            assert np.hypot(*centre) > 8 + cfg.world.object_radius


def test_calibration_reachability_and_candidates():
    assert ch4_calibration.reachable(0.0, 8.0) and ch4_calibration.reachable(-4.0, -4.0)
    assert not ch4_calibration.reachable(0.0, -7.9) and not ch4_calibration.reachable(9.0, 0.0)
    cands = ch4_calibration.candidates(ch4_calibration.CalibrationConfig(extra_centres=()))
    assert cands and all(ch4_calibration.reachable(x, y) for x, y in cands)

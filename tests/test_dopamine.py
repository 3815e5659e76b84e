"""The chapter-3 controller's pieces (systems/dopamine.py, models.md §2.2-2.3), worked by hand."""

import jax.numpy as jnp
import numpy as np
import pytest

from imjax.envs.eye_arm import EyeArmParams, EyeArmState, geometry, sensors
from imjax.systems import dopamine as d


def _sens(q=(90.0, 90.0), eye=(-4.0, 3.0), food=(-4.0, 4.0), distractor=False):
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    s = EyeArmState(f(q), f(eye), f(food), jnp.asarray(False), f((0, 0)), jnp.asarray(0), jnp.asarray(False),
                    jnp.asarray(False))
    return sensors(s, EyeArmParams(distractor=distractor), geometry())


def test_input_sizes_are_the_studys():
    s = _sens()
    assert d.eye_features(s, False, False).shape == (98,)
    assert d.eye_features(_sens(distractor=True), False, True).shape == (196,)
    assert d.arm_features(jnp.asarray([90.0, 90.0]), s, False, False).shape == (4802,)
    assert d.event_features(jnp.zeros(2), jnp.zeros(2)).shape == (d.EVENT_FEATURES,) == (2450,)


def test_the_touch_flag_selects_a_copy_or_is_an_rbf_dimension():
    x = jnp.asarray([1.0, 2.0])
    np.testing.assert_allclose(d.with_flag(x, True, False), [0, 0, 1, 2])
    np.testing.assert_allclose(d.with_flag(x, False, False), [1, 2, 0, 0])
    # two centres 1 apart: s = 0.5 / sqrt(2 ln 2), the other centre at exp(-1 / (2 s²)) = 2^-4
    np.testing.assert_allclose(d.with_flag(x, True, True), [0.0625, 0.125, 1, 2], rtol=1e-5)


def test_an_unseen_object_and_a_hand_off_the_retina_give_zeros():
    s = _sens(q=(0.0, 0.0), eye=(-7.0, 0.0), food=(-1.0, 1.0))  # the hand at (8, 0): 15 from the fovea
    assert not bool(s.hand_seen)
    assert float(jnp.abs(d.arm_features(jnp.asarray([0.0, 0.0]), s, False, False)).sum()) == 0.0
    assert float(d.arm_features(jnp.asarray([0.0, 0.0]), s, False, True).sum()) > 0.0
    hidden = s._replace(food_seen=jnp.asarray(False))
    assert float(jnp.abs(d.eye_features(hidden, False, False)).sum()) == 0.0


def test_one_predictor_td_update_by_hand():
    """P_{t-1} = σ(0) = 0.5 from zero weights; A_t = 1, P_t = 0.6, γ_p = 0.7, η_p = 0.1:
    δ = 1 + 0.7 · 0.6 − 0.5 = 0.92; w += 0.1 · 0.92 · a_{t-1}; the bias stays at 0 (eq. 3.12), or in the
    variant with a learned bias b += 0.092. At a world event P_t = 0."""
    feat = jnp.asarray([0.5, 0.0, 1.0])
    w, b = jnp.zeros(3), jnp.zeros(())
    p_prev = d.event_prediction(w, b, feat)
    assert float(p_prev) == 0.5
    w2, b2, delta = d.event_td_update(w, b, feat, 1.0, 0.6, p_prev, False, 0.7, 0.1)
    assert float(delta) == pytest.approx(0.92)
    np.testing.assert_allclose(w2, [0.046, 0.0, 0.092], rtol=1e-6)
    assert float(b2) == 0.0
    w3, b3, _ = d.event_td_update(w, b, feat, 1.0, 0.6, p_prev, False, 0.7, 0.1, learn_bias=True)
    np.testing.assert_array_equal(w3, w2)
    assert float(b3) == pytest.approx(0.092)
    _, _, end = d.event_td_update(w, b, feat, 0.0, 0.6, p_prev, True, 0.7, 0.1)
    assert float(end) == pytest.approx(-0.5)


def test_reinforcement_per_condition_uses_the_prediction_made_before_the_step():
    events, preds = jnp.asarray([1.0, 0.0]), jnp.asarray([0.3, 0.4])  # fovea on: 1 − 0.3; touch off: max(0, −0.4)
    r = {c: float(d.reinforcement(d.CONDITIONS.index(c), False, 15.0, events, preds, True, 0.0001)) for c in d.CONDITIONS}
    assert r["intrinsic"] == pytest.approx(0.7 - 0.0001)
    assert r["subtasks"] == pytest.approx(1.0 - 0.0001)  # P ≡ 0
    assert r["extrinsic"] == pytest.approx(-0.0001)
    assert float(d.reinforcement(d.EXTRINSIC, True, 15.0, events, preds, False, 0.0001)) == 15.0


def test_event_features_code_offset_and_displacement_together():
    a = d.event_features(jnp.asarray([0.0, 7.0]), jnp.asarray([25.0, -25.0]))
    x, y = np.asarray(a[:1225]).reshape(35, 35), np.asarray(a[1225:]).reshape(35, 35)
    assert np.unravel_index(x.argmax(), x.shape) == (17, 34) and x.max() == pytest.approx(1.0)  # centre offset, top Δ
    assert np.unravel_index(y.argmax(), y.shape) == (34, 0)


def _params(reward_eat=15.0):
    from imjax.core import actor_critic

    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return d.DopamineParams(jnp.asarray(d.INTRINSIC), actor_critic.params(0.9, 0.02, 0.2), f(0.02),
                            f(0.2), f(0.7), f(0.00008), f(reward_eat), f(0.0001), geometry(), d.codings())


def test_in_the_intrinsic_condition_foveation_rises_and_a_run_is_deterministic():
    """4 replications, 10,000 steps (250 trials of the 40-step time-out at first): the share of test steps
    with the food in the fovea rises (Rf rewards foveating), and the same keys give the same arrays. With the
    §2.5 variant's fovea disk (radius 0.5): the default point fovea is found rarely at first, and foveation
    had not risen within 30,000 steps (measured: 0.003 of test steps before and after), too long a run here."""
    import jax

    system = d.DopamineSystem(d.DopamineSpec(), trials_per_segment=1000)
    p = _params()._replace(geometry=geometry(fovea_radius=0.5))
    keys = jax.random.split(jax.random.key(0), 4)

    @jax.jit
    def run(keys):
        st = jax.vmap(lambda k: system.init(k, p))(keys)
        before = jax.vmap(lambda x, k: system.test(x, k, p, 50))(st, keys)
        st = jax.lax.fori_loop(0, 10_000, lambda _, s: jax.vmap(lambda x: system.train_step(x, p))(s), st)
        return st, before, jax.vmap(lambda x, k: system.test(x, k, p, 50))(st, keys)

    st, before, after = run(keys)
    look_before, look_after = (d.test_fractions(x, 50)["look_steps"] for x in (before, after))
    b, a = float(look_before.mean()), float(look_after.mean())
    assert b < 0.05 and a > 0.1 and a > 2.5 * b, (before, after)  # measured: 0.038 -> 0.132
    assert (np.asarray(st.trials_done) >= 250).all()
    assert float(st.block.reward_events[:, 0].sum()) > 0  # Rf was earned
    again = run(keys)
    np.testing.assert_array_equal(np.asarray(again[2]), np.asarray(after))
    np.testing.assert_array_equal(np.asarray(again[0].arm.actor_w), np.asarray(st.arm.actor_w))


def test_a_chapter_3_run_of_both_setups_reports(tmp_path):
    """The experiment on the engine: set-ups 1 and 2 (two groups), two Re values traced in each, a report."""
    import json

    from imjax.config import dumps_toml, to_dict
    from imjax.engine import io
    from imjax.experiments import ch3
    from imjax.experiments.runs import report, run_config

    cfg = ch3.Ch3Config(setups=(1, 2), conditions=("intrinsic",), reward_eat=(5.0, 30.0), replications=1,
                        protocol=ch3.Ch3Protocol(trials=20, trials_per_segment=20, test_trials=2))
    path = tmp_path / "ch3.toml"
    io.write_text(path, dumps_toml(to_dict(cfg)))

    class Args:
        out, resume, overwrite, max_segments, max_seconds, no_progress, no_report = tmp_path / "run", False, False, \
            None, None, True, True

    run_config(path, Args())
    text = report(tmp_path / "run")
    table = json.loads((tmp_path / "run" / "replications.json").read_text())
    assert [(r["setup"], r["reward_eat"]) for r in table] == [(1, 5.0), (1, 30.0), (2, 5.0), (2, 30.0)]
    assert "| 2 | intrinsic | 30 | 1 |" in text and (tmp_path / "run" / "figures" / "curves.png").exists()


def test_the_grasp_units_error_under_each_reading():
    """§2.2/§2.5: o^n − o of the grasp unit is the binary action minus o ("binary"), the noisy sigmoid minus o
    ("noise"), or binary(o + noise) − binary(o) ("change"); o = σ(b) = 0.6 here, over many noise draws."""
    import jax

    from imjax.core import actor_critic

    system = d.DopamineSystem(d.DopamineSpec(), trials_per_segment=10)
    eye = actor_critic.init(system.n_eye, 2)
    arm = actor_critic.init(system.n_arm, 3)._replace(actor_b=jnp.asarray([0.0, 0.0, np.log(0.6 / 0.4)], jnp.float32))
    x_eye, x_arm = jnp.zeros(system.n_eye), jnp.zeros(system.n_arm)
    keys = jax.random.split(jax.random.key(3), 64)
    for error in d.GRASP_ERRORS:
        p = _params()._replace(codings=d.codings(grasp_error=error))
        act = jax.vmap(lambda k, p=p: system.act(k, eye, arm, x_eye, x_arm, p))(keys)
        o, o_n, grasp = act.o_arm[:, 2], act.o_arm_noisy[:, 2], act.grasp.astype(np.float32)
        np.testing.assert_allclose(o, 0.6, rtol=1e-6)
        assert 0 < float(grasp.mean()) < 1  # noise U[−0.2, 0.2] around 0.6 crosses 0.5 sometimes
        expected = {"binary": grasp - o, "noise": np.clip(o + (o_n - o), 0, 1) - o, "change": grasp - 1.0}[error]
        np.testing.assert_allclose(o_n - o, expected, atol=1e-6, err_msg=error)
    noisy = jax.vmap(lambda k: system.act(k, eye, arm, x_eye, x_arm, _params()._replace(
        codings=d.codings(grasp_error="noise"))))(keys)
    assert not np.allclose(noisy.o_arm_noisy[:, 2], np.round(noisy.o_arm_noisy[:, 2]))  # not binary


def test_the_predictors_planned_displacement_executed_or_before_noise():
    """§2.3/§2.5: the planned displacement is the executed (noisy, clipped) move, or under "before_noise" the
    move of the command before its noise: eye (2o − 1) · 8, hand FK(q + (2o − 1) · 25°) − FK(q), worked here
    from the actors' outputs σ(b) with the joints far from their limits and the eye mid-table."""
    import jax

    from imjax.core import actor_critic
    from imjax.envs import arm2d, eye_arm

    system = d.DopamineSystem(d.DopamineSpec(), trials_per_segment=10)
    eye = actor_critic.init(system.n_eye, 2)._replace(actor_b=jnp.asarray([0.1, -0.1], jnp.float32))
    arm = actor_critic.init(system.n_arm, 3)._replace(actor_b=jnp.asarray([0.2, -0.3, 0.0], jnp.float32))
    world = eye_arm.reset(jax.random.key(1), system.spec.world, geometry())
    world = world._replace(q=jnp.asarray([90.0, 90.0]), eye=jnp.asarray([-3.5, 2.0]))
    x_eye, x_arm = jnp.zeros(system.n_eye), jnp.zeros(system.n_arm)
    for mode in d.PREDICTOR_DISPLACEMENTS:
        p = _params()._replace(codings=d.codings(predictor_displacement=mode))
        act = system.act(jax.random.key(2), eye, arm, x_eye, x_arm, p)
        _, moved = eye_arm.step(world, act.eye_delta, act.joint_delta, act.grasp, system.spec.world, p.geometry)
        planned = system.planned_moves(world, act, moved, p)
        if mode == "executed":
            np.testing.assert_array_equal(planned.eye, moved.eye)
            np.testing.assert_array_equal(planned.hand, moved.hand)
            continue
        o_e, o_a = 1 / (1 + np.exp(-np.asarray([0.1, -0.1]))), 1 / (1 + np.exp(-np.asarray([0.2, -0.3])))
        np.testing.assert_allclose(planned.eye, (2 * o_e - 1) * 8.0, rtol=1e-5)
        q = np.asarray([90.0, 90.0]) + (2 * o_a - 1) * 25.0
        hand = np.asarray(arm2d.hand_position(jnp.asarray(q, jnp.float32)) - arm2d.hand_position(world.q))
        np.testing.assert_allclose(planned.hand, hand, rtol=1e-5, atol=1e-6)
        assert not np.allclose(planned.eye, moved.eye, atol=1e-4)  # the noise is left out
        assert not np.allclose(planned.hand, moved.hand, atol=1e-4)

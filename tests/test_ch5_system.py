"""Chapter-5 systems (models.md §1.5, §4.2-4.3): noise, selectors, goal→expert maps, determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.envs import icub_reach
from imjax.experiments import ch5

CFG = ch5.Ch5Config(protocol=ch5.Ch5Protocol(trials=10, trials_per_segment=10))


@pytest.fixture(scope="module")
def world():
    return ch5.world_of(CFG)


@pytest.fixture(scope="module")
def systems(world):
    return ch5.build_systems(CFG, world)


@pytest.fixture(scope="module")
def ds(systems):
    return systems["DS"]


@pytest.fixture(scope="module")
def cs(systems):
    return systems["CS"]


def params(**changes):
    return ch5.params_of(CFG)._replace(**changes)


def test_noise_ema_by_hand(ds):
    p = params()
    key = jax.random.key(3)
    n = jnp.asarray([0.1, -0.2, 0.3, 0.0])
    competence = jnp.zeros(8).at[5].set(0.25)
    out = ds._noise_step(key, n, competence, jnp.int32(5), p)
    z = jax.random.normal(key, (4,))
    sd = 2.0 * (1 - 0.25)  # S_e = S (1 - d_e)
    np.testing.assert_allclose(out, n + 0.08 * (sd * z - n), rtol=1e-6)


def _touching_configuration(world, goal, arm, n=20000):
    rng = np.random.default_rng(goal)
    q = rng.uniform(np.asarray(world.lo), np.asarray(world.hi), size=(n, 8)).astype(np.float32)
    touch = np.asarray(jax.jit(jax.vmap(world.touching))(jnp.asarray(q)))[:, arm, goal]
    return q[np.argmax(touch)]


def test_a_reaching_trial_updates_every_level_by_hand(ds, world):
    p = params()
    st = jax.jit(ds.init)(jax.random.key(0), p)
    goal, expert = 1, 6  # expert 6 moves the left arm
    q = _touching_configuration(world, goal, icub_reach.LEFT)
    st = st._replace(arms=icub_reach.ArmsState(jnp.asarray(q), jnp.zeros(8)),
                     trial=st.trial._replace(goal=jnp.int32(goal), expert=jnp.int32(expert), p_start=jnp.float32(0.0)))
    out = jax.jit(ds.train_step)(st, p)
    assert int(out.trials_done) == 1 and int(out.block.success[0]) == 1 and int(out.block.steps[0]) == 1
    np.testing.assert_allclose(out.competence, np.eye(8)[expert] * 0.0005, rtol=1e-6)  # d_e: noise S (1 - d_e) shrinks
    expected_q = np.zeros((4, 8))
    expected_q[goal, expert] = 0.35  # EMA of success for this goal-expert pair only
    np.testing.assert_allclose(out.expert_q, expected_q, rtol=1e-6)
    np.testing.assert_allclose(out.tp, np.eye(4)[goal] * 0.05, rtol=1e-6)  # TP delta rule, η = 0.05
    np.testing.assert_array_equal(out.goal_q, np.zeros(4))  # PEI is 0 before 2T = 80 attempts
    assert int(out.history.count[goal]) == 1 and float(out.history.errors[goal, 0]) == 1.0
    # the next trial was drawn and its arm reset (not touching any sphere)
    assert int(out.trial.t) == 0
    arm = int(ds.own_variant.expert_arms[int(out.trial.expert)])
    assert not bool(jnp.any(jax.jit(world.touching)(out.arms.q)[arm]))


def test_ds_draws_goal_then_that_goals_expert(ds):
    p = params()
    st = jax.jit(ds.init)(jax.random.key(1), p)
    new_trial = jax.jit(ds._new_trial)
    goal_q = jnp.asarray([0.0, 0.0, 1.0, 0.0])  # τ = 0.008: goal 3 (index 2) always
    expert_q = jnp.zeros((4, 8)).at[2, 5].set(1.0)  # for that goal, expert 6 (index 5, left arm)
    for seed in range(5):
        _, trial = new_trial(jax.random.key(seed), st.arms, goal_q, expert_q, st.tp, p)
        assert (int(trial.goal), int(trial.expert)) == (2, 5)
        assert int(ds.own_variant.expert_arms[5]) == icub_reach.LEFT


def test_cs_map_is_fixed_by_side(cs):
    p = params()
    st = jax.jit(cs.init)(jax.random.key(2), p)
    new_trial = jax.jit(cs._new_trial)
    assert cs.spec.n_experts == 4
    right, left = icub_reach.RIGHT, icub_reach.LEFT
    np.testing.assert_array_equal(cs.own_variant.expert_arms, [right, right, left, left])
    y = np.asarray(icub_reach.SPHERE_CENTRES)[:, 1]
    np.testing.assert_array_equal(np.asarray(cs.own_variant.expert_arms) == icub_reach.RIGHT, y > 0)  # y > 0: robot's right
    for g in range(4):
        _, trial = new_trial(jax.random.key(g), st.arms, jnp.eye(4)[g], st.expert_q, st.tp, p)
        assert int(trial.goal) == g and int(trial.expert) == g

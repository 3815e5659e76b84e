"""The chapter-5 world (models.md §4.1): reachability of the spheres, touch, velocity response, starts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.envs import icub_reach as w


@pytest.fixture(scope="module")
def world():
    return w.ICubReach()


@pytest.fixture(scope="module")
def samples(world):
    """Fingertips of 40,000 random configurations within the limits (both arms move)."""
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(world.lo), np.asarray(world.hi)
    q = rng.uniform(lo, hi, size=(40000, 8)).astype(np.float32)
    tips = np.asarray(jax.jit(jax.vmap(world.fingertips))(jnp.asarray(q)))
    return q, tips


def test_every_sphere_is_reachable_by_each_arm(world, samples):
    q, tips = samples
    touching = jax.jit(world.touching)  # (eager, each call would run MJX op by op)
    for g, centre in enumerate(w.SPHERE_CENTRES):
        for arm in (w.RIGHT, w.LEFT):
            inside = np.linalg.norm(tips[:, arm] - np.asarray(centre), axis=1) < w.SPHERE_RADIUS
            assert inside.any(), f"sphere {g} not reached by arm {arm}"
            cfg = q[np.argmax(inside)]
            assert np.all(cfg >= np.asarray(world.lo)) and np.all(cfg <= np.asarray(world.hi))
            assert bool(touching(jnp.asarray(cfg))[arm, g])


def test_spheres_are_either_side_of_the_sagittal_plane():
    y = np.asarray(w.SPHERE_CENTRES)[:, 1]
    assert (y > 0).sum() == 2 and (y < 0).sum() == 2 and np.all(np.abs(y) < 0.1)


def test_kinematic_step_by_hand(world):
    q0 = jnp.asarray((np.asarray(world.lo) + np.asarray(world.hi)) / 2)
    s = w.ArmsState(q0, jnp.zeros(8))
    s1 = world.step(s, w.RIGHT, jnp.ones(4))  # command 1 → +1 rad/s on the right arm
    v = 0.05 / 0.15 * 1.0
    np.testing.assert_allclose(s1.v, [v] * 4 + [0] * 4, rtol=1e-6)
    np.testing.assert_allclose(s1.q, q0 + jnp.asarray([v * 0.05] * 4 + [0] * 4), rtol=1e-6)
    s2 = world.step(s1, w.RIGHT, jnp.ones(4))
    np.testing.assert_allclose(s2.v[:4], v + v * (1 - v), rtol=1e-5)
    # at a limit the joint stops and its velocity is 0
    at_hi = w.ArmsState(world.hi, jnp.ones(8))
    s3 = world.step(at_hi, w.LEFT, jnp.ones(4))
    np.testing.assert_array_equal(s3.q, world.hi)
    np.testing.assert_array_equal(s3.v, jnp.zeros(8))


def test_random_starts_touch_nothing_and_move_only_the_selected_arm(world):
    base = w.ArmsState(jnp.asarray((np.asarray(world.lo) + np.asarray(world.hi)) / 2), jnp.ones(8))
    keys = jax.random.split(jax.random.key(0), 64)
    arms = jnp.repeat(jnp.asarray([w.RIGHT, w.LEFT]), 32)  # the arm is data: one program for both

    @jax.jit
    def starts_and_touches(keys, arms):
        starts = jax.vmap(lambda k, arm: world.random_arm_start(k, base, arm))(keys, arms)
        return starts, jax.vmap(world.touching)(starts.q)

    starts, touch = starts_and_touches(keys, arms)
    for arm in (w.RIGHT, w.LEFT):
        rows = np.asarray(arms) == arm
        assert not bool(jnp.any(touch[rows, arm]))
        other = slice(4, 8) if arm == w.RIGHT else slice(0, 4)
        mine = slice(0, 4) if arm == w.RIGHT else slice(4, 8)
        np.testing.assert_array_equal(starts.q[rows][:, other], jnp.broadcast_to(base.q[other], (32, 4)))
        np.testing.assert_array_equal(starts.v[rows][:, mine], 0.0)
        assert float(jnp.std(starts.q[rows][:, mine])) > 0.1


def test_an_arms_touches_depend_only_on_its_own_joints(world):
    """What start_candidates relies on: a candidate for both arms at once tests either arm's touches
    exactly as the configuration that moves that arm alone (bit for bit: the chains are independent)."""
    cands = world.start_candidates(jax.random.key(3), 256)
    base = jnp.asarray((np.asarray(world.lo) + np.asarray(world.hi)) / 2)
    right, left = slice(0, 4), slice(4, 8)

    @jax.jit
    def both_and_alone(cands):  # one program: each arm's fingertips and touches with both arms moved, and alone
        alone = [jax.vmap(lambda c, m=m: base.at[m].set(c[m]))(cands) for m in (right, left)]
        return (jax.vmap(world.touching)(cands), jax.vmap(world.fingertips)(cands),
                [jax.vmap(world.fingertips)(q) for q in alone], [jax.vmap(world.touching)(q) for q in alone])

    both, tips, tips_alone, touch_alone = both_and_alone(cands)
    for arm in (w.RIGHT, w.LEFT):
        np.testing.assert_array_equal(tips[:, arm], tips_alone[arm][:, arm])
        np.testing.assert_array_equal(both[:, arm], touch_alone[arm][:, arm])
    assert bool(jnp.any(both)) and not bool(jnp.all(both))  # the draws do hit spheres sometimes


def test_dynamic_backend_follows_the_command(world):
    dyn = w.ICubReach(w.WorldParams(backend="dynamic"), model=world.mj_model)
    q0 = jnp.asarray((np.asarray(world.lo) + np.asarray(world.hi)) / 2)
    s = w.ArmsState(q0, jnp.zeros(8))
    step = jax.jit(lambda st: dyn.step(st, w.RIGHT, jnp.ones(4)))
    for _ in range(20):
        s = step(s)
    assert np.all(np.asarray(s.q[:4] - q0[:4]) > 0.05)  # the right arm moved up its ranges
    np.testing.assert_allclose(s.q[4:], q0[4:], atol=1e-3)  # the left one stayed


def test_dynamic_backend_with_clipped_limits_follows_the_solver_inside_the_range_and_stays_in_it(world):
    """world.dynamic_limits = "clip" takes the joint-limit rows out of mjx.step's solver (issue 43, point 4): away
    from the limits it moves as the solver-limited world does (no limit row then acts); pushed against them, the
    control step's clip holds every joint inside its range and stops it there."""
    solver = w.ICubReach(w.WorldParams(backend="dynamic"), model=world.mj_model)
    clip = w.ICubReach(w.WorldParams(backend="dynamic", dynamic_limits="clip"), model=world.mj_model)
    assert clip.mjx_model.opt.disableflags != solver.mjx_model.opt.disableflags
    q0 = jnp.asarray((np.asarray(world.lo) + np.asarray(world.hi)) / 2)
    start = w.ArmsState(q0, jnp.zeros(8))
    steps = [jax.jit(lambda st, c, dyn=dyn: dyn.step(st, w.RIGHT, c)) for dyn in (solver, clip)]
    for command, n in ((jnp.full(4, 0.6), 3), (jnp.ones(4), 120)):
        runs = []
        for step in steps if n == 3 else steps[1:]:
            s = start
            for _ in range(n):
                s = step(s, command)
            runs.append(s)
        if n == 3:  # mid-range, slow: no limit reached
            np.testing.assert_allclose(runs[1].q, runs[0].q, atol=1e-5)
        else:
            q, v = np.asarray(runs[0].q), np.asarray(runs[0].v)
            assert np.all(q >= np.asarray(world.lo)) and np.all(q <= np.asarray(world.hi))
            at_limit = np.isclose(q, np.asarray(world.hi))[:4]
            assert at_limit.any() and np.all(v[:4][at_limit] == 0.0)  # the right arm reached a limit, held there
    with pytest.raises(ValueError, match="dynamic_limits"):
        w.WorldParams(dynamic_limits="soft")


def test_sphere_schedule_appears_lights_with_probability_and_a_limit():
    """models.md §5.5's sphere kinds as pure functions: one appears at trial 25,000, one lights only from
    15,000, one with probability 0.75, one on its first 10 lightings only."""
    schedule = w.SphereSchedule(appears_at=(0, 0, 25_000, 0), active_from=(0, 15_000, 0, 0),
                                light_probability=(1.0, 1.0, 1.0, 0.75), light_limit=(0, 0, 0, 10))
    s = w.spheres_at_trial(w.spheres_init(4), schedule, jnp.int32(20_000))
    np.testing.assert_array_equal(s.present, [True, True, False, True])
    touched = jnp.ones(4, bool)
    lit = w.light_spheres(s, schedule, touched, jnp.asarray([0.5, 0.5, 0.5, 0.8]), jnp.int32(10_000))
    np.testing.assert_array_equal(lit.lit, [True, False, False, False])  # not active yet; absent; u ≥ p
    lit = w.light_spheres(s, schedule, touched, jnp.asarray([0.5, 0.5, 0.5, 0.7]), jnp.int32(15_000))
    np.testing.assert_array_equal(lit.lit, [True, True, False, True])
    np.testing.assert_array_equal(w.light_spheres(s, schedule, ~touched, jnp.zeros(4), jnp.int32(15_000)).lit,
                                  [False] * 4)  # untouched spheres stay dark
    for _ in range(12):  # the fourth sphere lights on its first 10 lightings only
        s = w.light_spheres(s, schedule, touched, jnp.zeros(4), jnp.int32(30_000))
    np.testing.assert_array_equal(s.lit_count, [12, 12, 0, 10])
    assert not bool(s.lit[3])
    assert w.WorldParams().sphere_schedule == w.SphereSchedule.always(4)
    assert w.WorldParams().same_side_arms() == (w.RIGHT, w.RIGHT, w.LEFT, w.LEFT)  # y > 0 is the robot's right
    with pytest.raises(ValueError, match="one entry per sphere"):
        w.WorldParams(sphere_schedule=w.SphereSchedule.always(3))

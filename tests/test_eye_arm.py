"""The chapter-3 world (envs/eye_arm.py, models.md §2.1): geometry worked by hand, the reach of the table
and the mouth, the trial-start rules, and a scripted policy that eats."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.envs import arm2d
from imjax.envs.eye_arm import EyeArmParams, EyeArmState, geometry, reset, sensors, step, touch_distance

P, G = EyeArmParams(), geometry()
LOWER_MOUTH = (-4.0, -3.0, -2.3, -1.7)  # §2.5: the mouth one unit further from the table


def _state(q=(90.0, 90.0), eye=(-3.0, 2.0), food=(-3.0, 2.0), held=False, grip=(0.0, 0.0)):
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return EyeArmState(f(q), f(eye), f(food), jnp.asarray(held), f(grip), jnp.asarray(0, jnp.int32),
                       jnp.asarray(False), jnp.asarray(False))


def _hand_grid(step_deg=0.5) -> np.ndarray:
    a = np.arange(0.0, 180.0 + 1e-9, step_deg)
    q = np.stack(np.meshgrid(a, a), axis=-1).reshape(-1, 2)
    return np.asarray(arm2d.hand_position(jnp.asarray(q)))


def test_every_table_point_is_touchable_and_the_whole_mouth_reachable():
    hands = _hand_grid()
    x0, x1, y0, y1 = P.table
    table = np.stack(np.meshgrid(np.linspace(x0, x1, 29), np.linspace(y0, y1, 17)), axis=-1).reshape(-1, 2)
    nearest = np.array([np.min(np.linalg.norm(hands - p, axis=1)) for p in table])
    assert nearest.max() <= float(touch_distance(P, G))  # the far corner (-7, 4) is 8.06 from the shoulder
    assert nearest[np.argmax(np.linalg.norm(table, axis=1))] > 0.05  # … and not itself reachable
    for mx0, mx1, my0, my1 in (G.mouth.tolist(), LOWER_MOUTH):
        mouth = np.stack(np.meshgrid(np.linspace(mx0, mx1, 11), np.linspace(my0, my1, 7)), axis=-1).reshape(-1, 2)
        assert max(np.min(np.linalg.norm(hands - p, axis=1)) for p in mouth) < 0.05  # the joint grid's spacing


def test_sensors_by_hand():
    # the point fovea (§2.1): the food covers e within its own radius, 0.15
    s = sensors(_state(eye=(-3.0, 2.0), food=(-3.0 + 0.149, 2.0)), P, G)
    assert bool(s.fovea_food) and bool(s.food_seen)
    assert not bool(sensors(_state(eye=(-3.0, 2.0), food=(-3.0 + 0.151, 2.0)), P, G).fovea_food)
    disk = geometry(fovea_radius=0.5)  # the earlier default's fovea disk: overlap within 0.5 + 0.15
    assert bool(sensors(_state(eye=(-3.0, 2.0), food=(-3.0 + 0.649, 2.0)), P, disk).fovea_food)
    assert not bool(sensors(_state(eye=(-3.0, 2.0), food=(-3.0 + 0.651, 2.0)), P, disk).fovea_food)
    far = sensors(_state(eye=(-7.0, 0.0), food=(0.0, 0.5)), P, G)  # offset (7, 0.5): on the retina's edge
    assert bool(far.food_seen) and not bool(sensors(_state(eye=(-7.0, 0.0), food=(0.1, 0.5)), P, G).food_seen)
    hand = np.asarray(arm2d.hand_position(jnp.asarray([90.0, 90.0])))  # (-4, 4)
    np.testing.assert_allclose(hand, [-4.0, 4.0], atol=1e-5)
    assert bool(sensors(_state(food=hand + [0.249, 0.0]), P, G).touch)  # touch within 0.10 + 0.15
    assert not bool(sensors(_state(food=hand + [0.251, 0.0]), P, G).touch)
    assert not bool(sensors(_state(), P, G).fovea_distractor)
    two = EyeArmParams(distractor=True)
    d = sensors(_state(eye=(-3.5, 2.0)), two, G)
    assert bool(d.fovea_distractor) and bool(d.distractor_seen)
    np.testing.assert_allclose(d.distractor_offset, [0.0, 0.0])
    # the distractor's sensor, a point too: within the distractor's radius 0.2
    assert bool(sensors(_state(eye=(-3.5 + 0.199, 2.0)), two, G).fovea_distractor)
    assert not bool(sensors(_state(eye=(-3.5 + 0.201, 2.0)), two, G).fovea_distractor)


def test_held_food_moves_with_the_hand_and_is_dropped_on_release():
    hand = np.asarray(arm2d.hand_position(jnp.asarray([90.0, 90.0])))
    s0 = _state(food=hand + [0.1, 0.0])
    s1, moved = step(s0, jnp.zeros(2), jnp.asarray([-10.0, 0.0]), True, P, G)
    new_hand = np.asarray(arm2d.hand_position(jnp.asarray([80.0, 90.0])))
    assert bool(s1.held)
    np.testing.assert_allclose(s1.food, new_hand + [0.1, 0.0], atol=1e-5)  # rigid: its offset kept
    np.testing.assert_allclose(moved.hand, new_hand - hand, atol=1e-5)
    snap, _ = step(s0, jnp.zeros(2), jnp.asarray([-10.0, 0.0]), True, P, geometry(carry="snap"))
    np.testing.assert_allclose(snap.food, new_hand, atol=1e-5)
    s2, _ = step(s1, jnp.zeros(2), jnp.asarray([-10.0, 0.0]), False, P, G)
    assert not bool(s2.held)
    np.testing.assert_allclose(s2.food, s1.food)  # released: stays where it was
    away = _state(food=hand + [0.3, 0.0])  # not touching: a grasp takes nothing
    s3, _ = step(away, jnp.zeros(2), jnp.asarray([-10.0, 0.0]), True, P, G)
    assert not bool(s3.held) and np.allclose(s3.food, away.food)


def test_the_eye_is_clipped_to_the_table_and_a_step_ends_a_trial_by_hand():
    s, moved = step(_state(eye=(-1.0, 3.0)), jnp.asarray([8.0, 8.0]), jnp.zeros(2), False, P, G)
    np.testing.assert_allclose(s.eye, [0.0, 4.0])
    np.testing.assert_allclose(moved.eye, [1.0, 1.0])
    # food released beyond the table's edge falls
    hand = np.asarray(arm2d.hand_position(jnp.asarray([100.0, 100.0])))
    held = _state(q=(100.0, 100.0), food=hand, held=True)
    dropped, _ = step(held._replace(food=jnp.asarray([-3.5, -0.5])), jnp.zeros(2), jnp.zeros(2), False, P, G)
    assert bool(dropped.fallen) and bool(dropped.done)
    # held food whose centre enters the mouth is eaten
    qm = _ik(np.array([-3.5, -1.0]))
    at_mouth, _ = step(_state(q=qm, food=np.asarray(arm2d.hand_position(jnp.asarray(qm))), held=True),
                       jnp.zeros(2), jnp.zeros(2), True, P, G)
    assert bool(at_mouth.eaten) and not bool(at_mouth.fallen)


def test_trial_starts_follow_the_rules():
    states = jax.vmap(lambda k: reset(k, P, G))(jax.random.split(jax.random.key(0), 500))
    s = jax.vmap(lambda st: sensors(st, P, G))(states)
    hand = np.asarray(arm2d.hand_position(states.q))
    x0, x1, y0, y1 = P.table
    for p in (np.asarray(states.food), hand, np.asarray(states.eye)):
        assert ((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)).all()
    assert not np.asarray(s.touch).any() and not np.asarray(s.fovea_food).any()
    assert not np.asarray(states.held).any() and (np.asarray(states.steps) == 0).all()
    a = jax.vmap(lambda k: reset(k, P, G))(jax.random.split(jax.random.key(0), 500))
    np.testing.assert_array_equal(np.asarray(a.food), np.asarray(states.food))  # same key, same start


def _ik(target: np.ndarray) -> np.ndarray:
    """Joint angles (degrees) that put the hand at target (elbow bending counter-clockwise, §2.1)."""
    d = min(np.linalg.norm(target), 2 * arm2d.SEGMENT_LENGTH - 1e-6)
    beta = 2 * np.degrees(np.arccos(d / (2 * arm2d.SEGMENT_LENGTH)))
    alpha = (np.degrees(np.arctan2(target[1], target[0])) - beta / 2) % 360
    return np.array([alpha, beta])


@pytest.mark.parametrize("seed", range(5))
def test_a_scripted_policy_looks_reaches_grasps_carries_and_eats(seed):
    """Look at the food, move the hand to it (at most 25° per joint per step), grasp, carry it to the
    mouth's centre: the food is eaten within the 40 steps."""
    s = reset(jax.random.key(seed), P, G)
    m = G.mouth.tolist()
    mouth = np.array([(m[0] + m[1]) / 2, (m[2] + m[3]) / 2])
    looked = False
    for _ in range(P.max_steps):
        sens = sensors(s, P, G)
        looked |= bool(sens.fovea_food)
        target = mouth if bool(s.held) else np.asarray(s.food)
        dq = np.clip(_ik(target) - np.asarray(s.q), -25.0, 25.0)
        s, _ = step(s, np.clip(np.asarray(sens.food_offset), -8, 8), jnp.asarray(dq), bool(sens.touch) or bool(s.held), P, G)
        if bool(s.done):
            break
    assert looked and bool(s.eaten), (seed, s)

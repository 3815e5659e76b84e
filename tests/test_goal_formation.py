"""GRAIL's goal formation and matching (core/goal_formation.py, models.md §5.2-5.3): one learning step
worked by hand, goals forming from repeated events (not from an event seen 10 times), and matching
that fires only for the selected goal's own event."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.core import goal_formation as gf

H, W = 60, 80  # the down-sampled eye image (§5.1)


def disk(cx: float, cy: float, r: float) -> np.ndarray:
    """A binary 60 × 80 event map: the pixels of a lit sphere's disk."""
    y, x = np.mgrid[0:H, 0:W]
    return ((x - cx) ** 2 + (y - cy) ** 2 <= r * r).astype(np.float32)


def test_init_normalises_each_pixels_outgoing_weights():
    mem = gf.init(jax.random.key(0), H * W)
    assert mem.w.shape == mem.v.shape == (gf.N_GOALS, H * W)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(mem.w), axis=0), 1.0, rtol=1e-5)
    assert float(mem.w.min()) >= 0 and float(jnp.abs(mem.v).sum()) == 0


def test_one_presentation_by_hand():
    """2 goal units, 4 pixels, an event on pixels 0 and 1: x = (1, 1, 0, 0)/√2."""
    w = jnp.asarray([[0.6, 0.8, 0.0, 0.6], [0.8, 0.6, 1.0, 0.8]])
    v = jnp.asarray([[0.0, 0.1, 0.0, 0.0], [0.2, 0.0, 0.0, 0.3]])
    mem, g = gf.learn(gf.GoalMemory(w, v, jnp.ones(2, bool)), jnp.asarray([1.0, 1.0, 0.0, 0.0]))
    s = 1 / np.sqrt(2)
    # activations: unit 0: (0.6 + 0.8) s = 0.99, unit 1: (0.8 + 0.6) s = 0.99: a tie goes to the first unit
    assert int(g) == 0
    w0 = np.array([0.6 + 0.3 * s, 0.8 + 0.3 * s, 0.0, 0.6])
    np.testing.assert_allclose(mem.w[0], w0 / np.linalg.norm(w0), rtol=1e-6)
    np.testing.assert_allclose(mem.w[1], w[1])  # only the winner learns
    post = 0.7 * np.array([s, s, 0, 0]) + np.array([0.0, 0.1, 0.0, 0.0])  # x_j = 0.7 x + v_winner
    np.testing.assert_allclose(mem.v[0], np.clip(v[0] + 0.08 * (1 - 0.5) * post, 0, 0.3), rtol=1e-6)
    np.testing.assert_allclose(mem.v[1], np.clip(v[1] + 0.08 * (0 - 0.5) * post, 0, 0.3), rtol=1e-6)  # decays
    same, _ = gf.learn(gf.GoalMemory(w, v, jnp.ones(2, bool)), jnp.asarray([1.0, 1.0, 0.0, 0.0]), gate=False)
    np.testing.assert_array_equal(same.w, w)


def test_a_padded_unit_never_wins_and_the_decay_is_one_over_the_active_units():
    """The by-hand case above with a third, inactive row whose weights would win: the same step as the
    2-unit network (1/2 in the decay, not 1/3), and the padded row stays as it was."""
    w = jnp.asarray([[0.6, 0.8, 0.0, 0.6], [0.8, 0.6, 1.0, 0.8], [5.0, 5.0, 5.0, 5.0]])
    v = jnp.asarray([[0.0, 0.1, 0.0, 0.0], [0.2, 0.0, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0]])
    event = jnp.asarray([1.0, 1.0, 0.0, 0.0])
    padded, g = gf.learn(gf.GoalMemory(w, v, jnp.asarray([True, True, False])), event)
    small, g2 = gf.learn(gf.GoalMemory(w[:2], v[:2], jnp.ones(2, bool)), event)
    assert int(g) == int(g2) == 0
    np.testing.assert_array_equal(padded.w[:2], small.w)
    np.testing.assert_array_equal(padded.v[:2], small.v)
    np.testing.assert_array_equal(padded.w[2], w[2])
    np.testing.assert_array_equal(padded.v[2], 0.0)


learn = jax.jit(gf.learn)  # one compilation for the presentations below


def test_a_4_unit_network_inside_10_rows_learns_as_a_4_unit_network():
    """GRAIL4G inside a group of 10-unit systems (§5.4): init and a stream of four spheres' events give the
    4-unit network's winners, weights and formed goals; the 6 padded rows never win, never form."""
    key = jax.random.key(4)
    events = [jnp.asarray(disk(12 + 18 * i, 20 + 5 * i, 5.0)).reshape(-1) for i in range(4)]
    padded = gf.init(key, H * W, 10, active=np.arange(10) < 4)
    small = gf.init(key, H * W, 4)
    np.testing.assert_allclose(padded.w[:4], small.w, rtol=1e-6)
    assert not np.asarray(padded.w[4:]).any()
    order = np.random.default_rng(0).integers(0, 4, 160)
    for i in order:
        padded, g = learn(padded, events[i])
        small, g2 = learn(small, events[i])
        assert int(g) == int(g2) < 4
    np.testing.assert_allclose(padded.w[:4], small.w, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(padded.v[:4], small.v, rtol=1e-5, atol=1e-7)
    assert not np.asarray(padded.v[4:]).any()
    np.testing.assert_array_equal(gf.formed(padded)[:4], gf.formed(small))
    assert int(gf.formed(small).sum()) >= 3  # 4 units, 4 spheres: two may share a unit (the first 4 wins
    # normalise all 4 units; the one that then wins more of an event keeps it)


def _present(mem, event, times):
    for _ in range(times):
        mem, g = learn(mem, jnp.asarray(event).reshape(-1))
    return mem, int(g)


@pytest.mark.parametrize("radius", [4.0, 5.5, 6.3])  # 49, 97 and 121 pixels
def test_a_repeated_event_forms_a_goal_within_15_to_40_presentations_and_10_form_none(radius):
    event = disk(40, 30, radius)
    mem = gf.init(jax.random.key(1), H * W)
    counts = []
    for _ in range(60):
        mem, g = _present(mem, event, 1)
        counts.append(bool(gf.formed(mem)[g]))
    first = counts.index(True) + 1
    assert 15 <= first <= 40, (event.sum(), first)
    assert not any(counts[:10])  # an event seen only 10 times forms no goal (§5.5, exp. 3)
    assert int(gf.formed(mem).sum()) == 1  # one goal, the winner's


def test_matching_fires_only_for_the_selected_goals_own_event():
    a, b = disk(20, 20, 5.5), disk(60, 40, 5.5)  # two spheres, disjoint pixels
    mem = gf.init(jax.random.key(2), H * W)
    for _ in range(40):
        mem, ga = learn(mem, jnp.asarray(a).reshape(-1))
        mem, gb = learn(mem, jnp.asarray(b).reshape(-1))
    assert int(ga) != int(gb) and bool(gf.formed(mem)[ga]) and bool(gf.formed(mem)[gb])
    assert int(gf.winner(mem, a)) == int(ga) and int(gf.winner(mem, b)) == int(gb)  # each event's own unit
    none = np.zeros(H * W, np.float32)
    assert bool(gf.matched(mem, ga, a.reshape(-1))) and bool(gf.matched(mem, gb, b.reshape(-1)))
    assert not bool(gf.matched(mem, ga, b.reshape(-1))) and not bool(gf.matched(mem, gb, a.reshape(-1)))
    assert not bool(gf.matched(mem, ga, none))
    assert float(gf.erm_activation(mem, ga, a.reshape(-1)).max()) > gf.MATCH_THRESHOLD


def test_vmapped_memories_equal_single_ones():
    keys = jax.random.split(jax.random.key(3), 3)
    events = jnp.stack([jnp.asarray(disk(20 + 15 * i, 30, 5.0)).reshape(-1) for i in range(3)])
    batch = jax.vmap(lambda k: gf.init(k, H * W))(keys)
    batch, g = jax.vmap(gf.learn)(batch, events)
    for i in range(3):
        one, gi = gf.learn(gf.init(keys[i], H * W), events[i])
        np.testing.assert_array_equal(batch.v[i], one.v)
        assert int(g[i]) == int(gi)

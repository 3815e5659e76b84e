"""Exact small cases of the core components (models.md §1), worked by hand."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.core import actor_critic, predictors, rbf, selector, signals


def test_rbf_half_way_is_half_and_centre_is_one():
    g = rbf.RBFGrid((0.0,), (180.0,), (10,))
    a = rbf.activations(g, jnp.array([10.0]))  # half-way between centres 0 and 20
    np.testing.assert_allclose(a[0], 0.5, rtol=1e-6)
    np.testing.assert_allclose(a[1], 0.5, rtol=1e-6)
    np.testing.assert_allclose(rbf.activations(g, jnp.array([40.0]))[2], 1.0, rtol=1e-6)


def test_rbf_grid_is_product_row_major_and_clipped():
    g = rbf.RBFGrid((0.0, -25.0), (180.0, 25.0), (10, 5))
    x = jnp.array([30.0, 3.0])
    a = rbf.activations(g, x)
    assert a.shape == (50,)
    s0, s1 = g.widths()
    i, j = 2, 3  # centre (40, 12.5)
    expect = math.exp(-((30 - 40) ** 2) / (2 * s0**2) - ((3 - 12.5) ** 2) / (2 * s1**2))
    np.testing.assert_allclose(a[i * 5 + j], expect, rtol=1e-5)
    np.testing.assert_allclose(rbf.activations(g, jnp.array([-50.0, 99.0])), rbf.activations(g, jnp.array([0.0, 25.0])))



def test_rbf_one_hot_outer_product_equals_the_broadcast_one_bit_for_bit(monkeypatch):
    """The CPU's form of the outer product (each axis spread over the units by a one-hot matrix product, then
    multiplied) gives the broadcast form's bits, jitted and vmapped, on grids of 1-4 dimensions, inputs inside,
    on the centres and outside the box (clipped)."""
    for sizes in ((10,), (10, 5), (3, 4, 5), (5, 5, 5, 5)):
        g = rbf.RBFGrid((0.0,) * len(sizes), (180.0,) * len(sizes), sizes)
        x = jax.random.uniform(jax.random.key(len(sizes)), (64, len(sizes)), minval=-40.0, maxval=220.0)
        x = x.at[0].set(0.0).at[1].set(180.0).at[2].set(90.0)
        forms = {}
        for one_hot in (False, True):
            monkeypatch.setattr(rbf, "ONE_HOT_OUTER_PRODUCT", one_hot)
            forms[one_hot] = np.asarray(jax.jit(jax.vmap(lambda xi: rbf.activations(g, xi)))(x))
        np.testing.assert_array_equal(forms[True], forms[False], err_msg=str(sizes))
        assert forms[True].shape == (64, g.n_units) and (forms[True] > 0).any()

def test_rbf_rejects_bad_grid():
    with pytest.raises(ValueError, match="k >= 2"):
        rbf.RBFGrid((0.0,), (1.0,), (1,))


def test_one_td_update_by_hand():
    e = actor_critic.init(n_feat=2, n_out=1)
    e = e._replace(critic_w=jnp.array([0.5, 0.0]), actor_w=jnp.array([[0.0, 0.0]]))
    feat, feat_next = jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0])
    p = actor_critic.params(0.9, 0.1, 0.2, actor_bias="learned")  # the §1.2 variant, the earlier default
    v, v_next = actor_critic.value(e, feat), actor_critic.value(e, feat_next)
    delta = actor_critic.td_error(0.0, v, v_next, False, p.gamma)
    np.testing.assert_allclose(delta, 0.0 + 0.9 * 0.0 - 0.5)
    o = actor_critic.actor_output(e, feat)  # σ(0) = 0.5
    on = jnp.array([0.7])
    e2 = actor_critic.update(e, feat, o, on, delta, p)
    np.testing.assert_allclose(e2.critic_w, [0.5 + 0.1 * -0.5 * 1.0, 0.0], rtol=1e-6)
    g = (0.7 - 0.5) * 0.5 * 0.5
    np.testing.assert_allclose(e2.actor_w, [[0.2 * -0.5 * g, 0.0]], rtol=1e-6)
    np.testing.assert_allclose(e2.actor_b, [0.2 * -0.5 * g], rtol=1e-6)
    # the study's eq. 3.8 (the default): the same update of the input weights, the bias stays at 0
    fixed = actor_critic.update(e, feat, o, on, delta, actor_critic.params(0.9, 0.1, 0.2))
    np.testing.assert_array_equal(fixed.actor_b, [0.0])
    np.testing.assert_array_equal(fixed.actor_w, e2.actor_w)
    np.testing.assert_array_equal(fixed.critic_w, e2.critic_w)
    with pytest.raises(ValueError, match="actor_bias"):
        actor_critic.params(0.9, 0.1, 0.2, actor_bias="free")
    # terminal step: V_t = 0, reward 1
    np.testing.assert_allclose(actor_critic.td_error(1.0, 0.25, 123.0, True, 0.9), 0.75)
    # gate 0 leaves the expert unchanged
    e3 = actor_critic.update(e, feat, o, on, delta, p, gate=0.0)
    jax.tree.map(np.testing.assert_array_equal, e3, e)


def test_ema_step_and_softmax():
    q = selector.init(3)
    q = selector.update(q, jnp.int32(1), 1.0, 0.35)
    np.testing.assert_allclose(q, [0.0, 0.35, 0.0], rtol=1e-6)
    q = selector.update(q, jnp.int32(1), 0.0, 0.35)
    np.testing.assert_allclose(q[1], 0.35 * 0.65, rtol=1e-6)
    p = selector.probabilities(jnp.array([1000.0, 1000.0, 0.0]), 0.01)  # stable with huge values
    np.testing.assert_allclose(p, [0.5, 0.5, 0.0], atol=1e-6)
    p = selector.probabilities(jnp.array([0.0, 0.01]), 0.01)
    np.testing.assert_allclose(p[1] / p[0], math.e, rtol=1e-5)


def test_draw_follows_probabilities_and_uniform():
    keys = jax.random.split(jax.random.key(0), 4000)
    q = jnp.array([0.0, 0.01, 0.0])
    k = jax.vmap(lambda kk: selector.draw(kk, q, 0.01))(keys)
    freq = np.bincount(np.asarray(k), minlength=3) / 4000
    p = np.asarray(selector.probabilities(q, 0.01))
    np.testing.assert_allclose(freq, p, atol=0.03)
    ku = jax.vmap(lambda kk: selector.draw(kk, jnp.array([0.0, 100.0, 0.0]), 0.01, True))(keys)
    np.testing.assert_allclose(np.bincount(np.asarray(ku), minlength=3) / 4000, [1 / 3] * 3, atol=0.03)


def test_tp_delta_rule():
    w = predictors.tp_init(4)
    w = predictors.tp_update(w, 2, 1.0, 0.05)
    np.testing.assert_allclose(w, [0, 0, 0.05, 0], rtol=1e-6)
    w = predictors.tp_update(w, 2, 1.0, 0.05)
    np.testing.assert_allclose(w[2], 0.05 + 0.05 * 0.95, rtol=1e-6)


@pytest.mark.parametrize("sizes", [(7,), (10, 10), (10, 10, 5, 5), (3, 4, 5)])
def test_weighted_activation_sum_equals_naive_sum(sizes):
    grid = rbf.RBFGrid(tuple(0.0 for _ in sizes), tuple(10.0 for _ in sizes), sizes)
    rng = np.random.default_rng(1)
    xs = jnp.asarray(rng.uniform(-1, 11, (6, len(sizes))), jnp.float32)
    wts = jnp.asarray(rng.normal(size=6), jnp.float32)
    naive = sum(float(w) * rbf.activations(grid, x) for w, x in zip(wts, xs))
    np.testing.assert_allclose(rbf.weighted_activation_sum(grid, xs, wts), naive, rtol=1e-5, atol=1e-6)


def test_batched_delta_rule_equals_per_step_sum():
    grid = rbf.RBFGrid((0.0, 0.0, -25.0, -25.0), (180.0, 180.0, 25.0, 25.0), (10, 10, 5, 5))
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.uniform(0, 180, (5, 2)), rng.uniform(-25, 25, (5, 2))], axis=1).astype(np.float32)
    w = jnp.asarray(rng.normal(size=(3, grid.n_units)).astype(np.float32) * 0.01)
    preds = np.array([float(jax.nn.sigmoid(w[1] @ rbf.activations(grid, jnp.asarray(x)))) for x in xs])  # P_t = σ(w_k · a_t)
    steps = 4  # the 5th row is past the trial's end and must be ignored
    row = predictors.delta_rule_row(grid, jnp.asarray(xs), jnp.asarray(preds, jnp.float32), steps, 1.0)
    expect = sum((1.0 - p) * np.asarray(rbf.activations(grid, jnp.asarray(x))) for x, p in zip(xs[:steps], preds))
    np.testing.assert_allclose(row, expect, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(predictors.trial_mean_error(jnp.asarray(preds), steps, 1.0),
                               np.mean(1 - preds[:steps]), rtol=1e-5)
    np.testing.assert_allclose(predictors.trial_mean_error(jnp.asarray(preds), steps, 0.0), np.mean(preds[:steps]),
                               rtol=1e-5)


def test_predictor_td_error_and_kb():
    np.testing.assert_allclose(predictors.predictor_td_error(0.0, 0.5, 0.2, False, 0.99), 0.99 * 0.5 - 0.2, rtol=1e-6)
    np.testing.assert_allclose(predictors.predictor_td_error(1.0, 0.5, 0.2, True, 0.99), 0.8, rtol=1e-6)
    w = jnp.zeros((2, 3))  # KB: two linear outputs, weights 0 at start
    f = jnp.array([1.0, 0.5, 0.0])
    w = w + 0.1 * predictors.delta_rule_increment(jnp.array([0.2, 0.4]), w @ f, f)  # Δw = η (target - y) a
    np.testing.assert_allclose(w, [[0.02, 0.01, 0.0], [0.04, 0.02, 0.0]], rtol=1e-6)


def test_pei_value_from_known_history():
    h = signals.history_init(n_tasks=2, window=2)  # T = 2: needs 4 attempts
    for e in (0.9, 0.7):
        h = signals.history_push(h, 0, e)
    assert float(signals.pei(h, 0, 0)) == 0.0  # fewer than 2T attempts
    for e in (0.3, 0.1):
        h = signals.history_push(h, 0, e)
    # older mean (0.9+0.7)/2 = 0.8, newer (0.3+0.1)/2 = 0.2
    np.testing.assert_allclose(signals.pei(h, 0, 0), 0.6, rtol=1e-6)
    np.testing.assert_allclose(signals.pei(h, 0, 1), 0.6, rtol=1e-6)
    h = signals.history_push(h, 0, 0.9)  # window slides: older (0.7, 0.3) = 0.5, newer (0.1, 0.9) = 0.5
    np.testing.assert_allclose(signals.pei(h, 0, 0), 0.0, atol=1e-6)
    h = signals.history_push(h, 0, 0.9)  # older (0.3, 0.1) = 0.2, newer (0.9, 0.9): signed = -0.7
    np.testing.assert_allclose(signals.pei(h, 0, 0), 0.7, rtol=1e-5)
    np.testing.assert_allclose(signals.pei(h, 0, 1), -0.7, rtol=1e-5)
    np.testing.assert_allclose(signals.pei(h, 0, 2), 0.0)
    assert int(h.count[1]) == 0 and float(signals.pei(h, 1, 0)) == 0.0
    h2 = signals.history_push(h, 1, 0.5, gate=False)
    assert int(h2.count[1]) == 0


def test_competence_pe():
    assert float(signals.competence_pe(True, 0.3)) == pytest.approx(0.7)
    assert float(signals.competence_pe(False, 0.3)) == 0.0


def test_components_jit_keep_shapes_and_finite():
    g = rbf.RBFGrid((0.0, 0.0), (180.0, 180.0), (10, 10))
    f = jax.jit(lambda x: rbf.activations(g, x))(jnp.array([33.0, 150.0]))
    assert f.shape == (100,) and bool(jnp.all(jnp.isfinite(f)))
    e = actor_critic.init(100, 2, n_experts=8)
    o = jax.jit(lambda e_, f_: actor_critic.actor_output(actor_critic.select(e_, 3), f_))(e, f)
    assert o.shape == (2,)
    np.testing.assert_allclose(o, [0.5, 0.5])


def test_any_replication_is_one_unbatched_answer_under_the_engines_vmap_and_x_elsewhere():
    from imjax.core.replications import REPLICATIONS, any_replication

    def branch(x):  # a cond on the answer: under the named vmap it stays one branch for the whole batch
        return jax.lax.cond(any_replication(x), lambda: jnp.float32(2.0), lambda: jnp.float32(1.0))

    named = jax.vmap(branch, axis_name=REPLICATIONS)
    np.testing.assert_array_equal(named(jnp.array([False, True, False])), [2.0, 2.0, 2.0])  # one event: all branch
    np.testing.assert_array_equal(named(jnp.array([False, False])), [1.0, 1.0])
    assert "cond" in str(jax.make_jaxpr(named)(jnp.array([False, True])))  # a branch, not a select of both
    np.testing.assert_array_equal(jax.vmap(branch)(jnp.array([False, True])), [1.0, 2.0])  # unnamed: per replication
    assert "cond" not in str(jax.make_jaxpr(jax.vmap(branch))(jnp.array([False, True])))  # ... both computed
    assert not bool(any_replication(jnp.array(False)))


def _level1_like(maps):
    """A goal-formation step whose map is built inside it from booleans (the chain XLA rounds differently in a
    batch of one than in a batch of two or more)."""
    from imjax.core import goal_formation
    from imjax.envs import vision

    def fn(value, lit, gate):
        event_map = vision.event_map(maps, lit).reshape(-1)
        memory, winner = goal_formation.learn(value[0], event_map, gate=gate)
        return memory, winner

    return fn


def test_only_where_runs_fn_for_only_the_replications_where_x_holds_with_the_batched_arithmetic():
    """replications.only_where under a vmap: fn's result where x holds, the value elsewhere, bit for bit the same
    as fn vmapped over the whole batch and selected; fn works on two rows at a time (a batch of two), whatever
    the batch's size; no replication, an odd number and all of them; a nested vmap; unbatched, x decides."""
    from imjax.core import goal_formation
    from imjax.core.replications import only_where

    maps = jax.random.uniform(jax.random.key(1), (4, 60, 80)) < 0.05  # level 1's sizes: 4,800 pixels, 10 goals
    fn = _level1_like(maps)
    for batch, p in ((1, 1.0), (2, 0.5), (5, 0.5), (12, 0.0), (12, 0.4), (12, 1.0)):
        ks = jax.random.split(jax.random.key(batch), 3)
        value = (jax.vmap(lambda k: goal_formation.init(k, 4800))(jax.random.split(ks[0], batch)),
                 jnp.full((batch,), -1, jnp.int32))
        lit = jax.random.uniform(ks[1], (batch, 4)) < 0.5
        x = jax.random.uniform(ks[2], (batch,)) < p
        gate = jnp.ones((batch,), bool)
        got = jax.jit(jax.vmap(lambda v, lit_, g, x_: only_where(x_, fn, v, lit_, g)))(value, lit, gate, x)
        every = jax.jit(jax.vmap(fn))(value, lit, gate)
        want = jax.tree.map(lambda a, b: jnp.where(x.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), every, value)
        for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            np.testing.assert_array_equal(g, w, err_msg=f"batch {batch}, {int(x.sum())} with x")
    jaxpr = str(jax.make_jaxpr(jax.vmap(lambda v, lit_, g, x_: only_where(x_, fn, v, lit_, g)))(value, lit, gate, x))
    assert "f32[2,10,4800]" in jaxpr and "f32[12,10,4800]" in jaxpr.split("while")[0]  # the loop's fn: two rows
    nested = jax.vmap(jax.vmap(lambda v, lit_, g, x_: only_where(x_, fn, v, lit_, g)))
    two = lambda a: a.reshape((3, 4) + a.shape[1:])  # noqa: E731
    got = nested(*jax.tree.map(two, (value, lit, gate, x)))
    np.testing.assert_array_equal(got[1], jax.tree.map(two, want)[1])
    np.testing.assert_allclose(got[0].w, jax.tree.map(two, want)[0].w, rtol=1e-6)
    one = jax.tree.map(lambda a: a[0], (value, lit, gate))
    for flag in (True, False):
        out = only_where(jnp.array(flag), fn, *one)
        ref = fn(*one) if flag else one[0]
        for g, w in zip(jax.tree.leaves(out), jax.tree.leaves(ref)):
            np.testing.assert_allclose(g, w, rtol=1e-6)


def test_threefry_unrolled_on_the_cpu_gives_the_rolled_loops_bits():
    """imjax/_cpu_threefry.py: the draws of a jitted function equal those JAX's rolled CPU lowering gave
    (values taken with plain jax, before imjax registered the unrolled one), and no loop is left."""
    from imjax import _cpu_threefry

    key = jax.random.key(0)
    f = jax.jit(lambda k: (jax.random.normal(k, (5,)), jax.random.uniform(jax.random.fold_in(k, 3), (3,)),
                           jax.random.key_data(jax.random.split(k, 2))))
    normal, uniform, split = f(key)
    np.testing.assert_array_equal(np.asarray(normal, np.float32), np.float32(
        [1.622642159461975, 2.0252647399902344, -0.4335944354534149, -0.07861734926700592, 0.17609089612960815]))
    np.testing.assert_array_equal(np.asarray(uniform, np.float32),
                                  np.float32([0.26698946952819824, 0.733950138092041, 0.9537230730056763]))
    np.testing.assert_array_equal(np.asarray(split), np.uint32([[1797259609, 2579123966], [928981903, 3453687069]]))
    if jax.default_backend() == "cpu" and _cpu_threefry.UNROLLED:
        assert "while" not in f.lower(key).as_text()

"""The chapter-4 predictors step by step, against hand-worked updates (models.md §1.4)."""

import jax.numpy as jnp
import numpy as np
import pytest

from imjax.core import rbf
from imjax.systems.predictor_families import KINDS, PredictorParams, TaskPredictors

GRID = rbf.RBFGrid((0.0, 0.0), (180.0, 180.0), (2, 2))
SA_GRID = rbf.RBFGrid((0.0, 0.0, -25.0, -25.0), (180.0, 180.0, 25.0, 25.0), (2, 2, 2, 2))
Q1, Q2, Q3 = jnp.array([0.0, 0.0]), jnp.array([30.0, 60.0]), jnp.array([60.0, 90.0])
DQ = jnp.array([25.0, 25.0])
ALL = ("kb", "none", "sap", "sp", "tp")


def params(kind, td_rule=False, lr=0.1):
    return PredictorParams(jnp.asarray(KINDS[kind], jnp.int32), jnp.float32(lr), jnp.asarray(td_rule), jnp.float32(0.99))


def two_step_trial(kinds, kind, td_rule, reach, k=1):
    fam = TaskPredictors(3, GRID, SA_GRID, kinds)
    p = params(kind, td_rule)
    w = fam.init()
    tr = fam.trial_init(w, k)
    w, tr = fam.step(w, tr, k, Q1, DQ, Q2, jnp.array(False), jnp.array(False), p, 1.0)
    w, tr = fam.step(w, tr, k, Q2, DQ, Q3, jnp.array(reach), jnp.array(not reach), p, 1.0)
    return fam, p, w, tr


@pytest.mark.parametrize("kinds", [("sp",), ALL])
def test_sp_td_rule_two_steps_by_hand(kinds):
    fam, p, w, tr = two_step_trial(kinds, "sp", td_rule=True, reach=True)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    # both predictions are σ(0) = 0.5 (weights start at 0 and the first step changes nothing)
    expect = 0.1 * ((0.99 * 0.5 - 0.5) * f1 + (1.0 - 0.5) * f2)
    np.testing.assert_allclose(w[1, :4], expect, rtol=1e-5, atol=1e-7)
    assert float(jnp.abs(w[1, 4:]).sum()) == 0.0 and float(jnp.abs(w[jnp.array([0, 2])]).sum()) == 0.0
    error, pe, mean_p = fam.trial_end(tr, 1.0, p)
    np.testing.assert_allclose([error, pe, mean_p], [0.5, 0.5, 0.5], rtol=1e-6)


def test_sp_td_time_out_is_terminal_with_zero():
    _, _, w, _ = two_step_trial(("sp",), "sp", td_rule=True, reach=False)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    np.testing.assert_allclose(w[1], 0.1 * ((0.99 * 0.5 - 0.5) * f1 + (0.0 - 0.5) * f2), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("kinds", [("sp",), ALL])
def test_sp_delta_rule_after_trial(kinds):
    fam, p, w, tr = two_step_trial(kinds, "sp", td_rule=False, reach=False)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    np.testing.assert_allclose(w[1, :4], 0.1 * ((0.0 - 0.5) * f1 + (0.0 - 0.5) * f2), rtol=1e-5)
    error, pe, _ = fam.trial_end(tr, 0.0, p)
    np.testing.assert_allclose([error, pe], [0.5, 0.0], rtol=1e-6)


def test_sap_uses_state_and_command():
    _, _, w, _ = two_step_trial(ALL, "sap", td_rule=False, reach=True)
    f1 = rbf.activations(SA_GRID, jnp.concatenate([Q1, DQ]))
    f2 = rbf.activations(SA_GRID, jnp.concatenate([Q2, DQ]))
    np.testing.assert_allclose(w[1], 0.1 * 0.5 * (f1 + f2), rtol=1e-5)


@pytest.mark.parametrize("kinds", [("tp",), ALL])
def test_tp_trial(kinds):
    fam = TaskPredictors(3, GRID, SA_GRID, kinds)
    p = params("tp", lr=0.05)
    w = fam.init().at[2, 0].set(0.4)
    tr = fam.trial_init(w, 2)
    w2, tr = fam.step(w, tr, 2, Q1, DQ, Q2, jnp.array(True), jnp.array(False), p, 1.0)
    np.testing.assert_allclose(w2[2, 0], 0.4 + 0.05 * 0.6, rtol=1e-6)
    assert float(jnp.abs(w2).sum() - w2[2, 0]) == 0.0
    error, pe, pred = fam.trial_end(tr, 1.0, p)
    np.testing.assert_allclose([error, pe, pred], [0.6, 0.6, 0.4], rtol=1e-6)


def test_kb_step_uses_two_rows_and_every_step():
    fam = TaskPredictors(3, GRID, SA_GRID, ALL)
    p = params("kb", lr=0.1)
    w = fam.init()
    tr = fam.trial_init(w, 2)
    w2, tr = fam.step(w, tr, 2, Q2, DQ, Q3, jnp.array(False), jnp.array(False), p, 1.0)
    feat = rbf.activations(SA_GRID, jnp.concatenate([Q2, DQ]))
    np.testing.assert_allclose(w2[0], 0.1 * (60 / 180) * feat, rtol=1e-5)
    np.testing.assert_allclose(w2[1], 0.1 * (90 / 180) * feat, rtol=1e-5)
    np.testing.assert_array_equal(w2[2], 0.0)
    # prediction 0, target (60, 90)/180: error = mean(1/3, 1/2)
    e, pe, _ = fam.trial_end(tr, 0.0, p)
    np.testing.assert_allclose([e, pe], [5 / 12, 5 / 12], rtol=1e-5)


def test_none_learns_nothing_and_width_follows_kinds():
    fam = TaskPredictors(3, GRID, SA_GRID, ALL)
    _, _, w, tr = two_step_trial(ALL, "none", td_rule=False, reach=True)
    assert float(jnp.abs(w).sum()) == 0.0
    assert [float(x) for x in fam.trial_end(tr, 1.0, params("none"))] == [0.0, 0.0, 0.0]
    assert TaskPredictors(8, GRID, SA_GRID, ("tp",)).width == 1
    assert TaskPredictors(8, GRID, SA_GRID, ("sp", "tp")).width == 4
    assert TaskPredictors(8, GRID, SA_GRID, ("kb",)).width == 16
    with pytest.raises(ValueError, match="unknown predictor kind"):
        TaskPredictors(8, GRID, SA_GRID, ("xx",))


def test_sap_delta_rule_over_a_longer_trial_equals_the_per_step_sum():
    """Four steps with non-zero weights (so the P_t differ): Δw_k = η Σ_t (outcome - P_t) a_t at the
    end, and the PEI error = mean_t |outcome - P_t|."""
    fam = TaskPredictors(3, GRID, SA_GRID, ALL)
    p = params("sap", lr=0.2)
    rng = np.random.default_rng(0)
    w0 = fam.init().at[2].set(jnp.asarray(rng.normal(size=SA_GRID.n_units), jnp.float32))
    qs = [jnp.asarray(rng.uniform(0, 180, 2), jnp.float32) for _ in range(5)]
    dqs = [jnp.asarray(rng.uniform(-25, 25, 2), jnp.float32) for _ in range(4)]
    w, tr = w0, fam.trial_init(w0, 2)
    for t in range(4):
        last = t == 3
        w, tr = fam.step(w, tr, 2, qs[t], dqs[t], qs[t + 1], jnp.array(last), jnp.array(False), p, 1.0)
    feats = [np.asarray(rbf.activations(SA_GRID, jnp.concatenate([q, dq]))) for q, dq in zip(qs, dqs)]
    preds = [1 / (1 + np.exp(-float(np.dot(np.asarray(w0[2]), f)))) for f in feats]
    expect = np.asarray(w0[2]) + 0.2 * sum((1.0 - pt) * f for pt, f in zip(preds, feats))
    np.testing.assert_allclose(w[2], expect, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(w[:2], 0.0)
    error, pe, mean_p = fam.trial_end(tr, 1.0, p)
    np.testing.assert_allclose([error, pe, mean_p], [np.mean([1 - x for x in preds]), 1 - preds[-1], np.mean(preds)],
                               rtol=1e-5)

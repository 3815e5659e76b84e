"""The chapter-4 predictor families step by step, against hand-worked updates (SPEC.md §1.4)."""

import jax.numpy as jnp
import numpy as np

from imjax.core import rbf
from imjax.systems.predictor_families import ForwardModel, PredictorParams, StepwisePredictor, TaskPredictor

GRID = rbf.RBFGrid((0.0, 0.0), (180.0, 180.0), (2, 2))
Q1, Q2, Q3 = jnp.array([0.0, 0.0]), jnp.array([30.0, 60.0]), jnp.array([60.0, 90.0])
DQ = jnp.zeros(2)


def _two_step_trial(td_rule: bool, reach: bool):
    fam = StepwisePredictor(2, GRID, with_action=False)
    p = PredictorParams(lr=jnp.float32(0.1), td_rule=jnp.asarray(td_rule), gamma=jnp.float32(0.99))
    w = fam.init()
    tr = fam.trial_init(w, 1)
    w, tr = fam.step(w, tr, 1, Q1, DQ, Q2, jnp.array(False), jnp.array(False), p, 1.0)
    w, tr = fam.step(w, tr, 1, Q2, DQ, Q3, jnp.array(reach), jnp.array(not reach), p, 1.0)
    return fam, p, w, tr


def test_sp_td_rule_two_steps_by_hand():
    fam, p, w, tr = _two_step_trial(td_rule=True, reach=True)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    # both predictions are σ(0) = 0.5 (weights start at 0 and the first step changes nothing)
    expect = 0.1 * ((0.99 * 0.5 - 0.5) * f1 + (1.0 - 0.5) * f2)
    np.testing.assert_allclose(w[1], expect, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(w[0], 0.0)
    w_end, error, pe, mean_p = fam.trial_end(w, tr, 1, 1.0, p, 1.0)
    np.testing.assert_array_equal(w_end, w)  # the TD rule learns online only
    np.testing.assert_allclose([error, pe, mean_p], [0.5, 0.5, 0.5], rtol=1e-6)


def test_sp_td_time_out_is_terminal_with_zero():
    _, _, w, _ = _two_step_trial(td_rule=True, reach=False)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    np.testing.assert_allclose(w[1], 0.1 * ((0.99 * 0.5 - 0.5) * f1 + (0.0 - 0.5) * f2), rtol=1e-5, atol=1e-7)


def test_sp_delta_rule_after_trial():
    fam, p, w, tr = _two_step_trial(td_rule=False, reach=False)
    f1, f2 = rbf.activations(GRID, Q1), rbf.activations(GRID, Q2)
    np.testing.assert_allclose(w[1], 0.1 * ((0.0 - 0.5) * f1 + (0.0 - 0.5) * f2), rtol=1e-5)
    _, error, pe, _ = fam.trial_end(w, tr, 1, 0.0, p, 1.0)
    np.testing.assert_allclose([error, pe], [0.5, 0.0], rtol=1e-6)


def test_tp_and_kb_trials():
    tp = TaskPredictor(3)
    p = PredictorParams(lr=jnp.float32(0.05), td_rule=jnp.asarray(False), gamma=jnp.float32(0.99))
    w = tp.init().at[2].set(0.4)
    tr = tp.trial_init(w, 2)
    w2, error, pe, pred = tp.trial_end(w, tr, 2, 1.0, p, 1.0)
    np.testing.assert_allclose([w2[2], error, pe, pred], [0.4 + 0.05 * 0.6, 0.6, 0.6, 0.4], rtol=1e-6)
    kb = ForwardModel(rbf.RBFGrid((0.0, 0.0, -25.0, -25.0), (180.0, 180.0, 25.0, 25.0), (2, 2, 2, 2)))
    wk = kb.init()
    tr = kb.trial_init(wk, 0)
    wk2, tr = kb.step(wk, tr, 0, Q2, jnp.array([25.0, 25.0]), Q3, jnp.array(False), jnp.array(False), p, 1.0)
    # prediction 0, target (60, 90)/180: error = mean(1/3, 1/2)
    _, e, pe, _ = kb.trial_end(wk2, tr, 0, 0.0, p, 1.0)
    np.testing.assert_allclose([e, pe], [5 / 12, 5 / 12], rtol=1e-5)
    assert float(jnp.abs(wk2).sum()) > 0

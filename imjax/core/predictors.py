"""Predictors of goal achievement and the knowledge-based forward model (models.md §1.4).

Competence-based predictors (TP, SP, SAP and their TD forms) output P ∈ [0, 1], the expectation
that the selected task is achieved before the trial's time-out; each task has its own weights.
KB predicts the next state and is shared by all tasks. The chapter-4 predictors behind one interface
(systems/predictor_families.py) and the Pallas kernel are built from these pieces; TP serves chapter 5.
"""

from __future__ import annotations

import jax.numpy as jnp

from imjax.core import indexing, rbf


def delta_rule_increment(target, prediction, feat) -> jnp.ndarray:
    """(target - prediction) a: the delta rule's weight change without η, for linear outputs
    (scalar or vector target/prediction; a vector gives one row per output)."""
    err = jnp.asarray(target) - prediction
    return err[..., None] * feat


# --- TP: one linear unit per task, one prediction per trial -------------------------------------


def tp_init(n_tasks: int) -> jnp.ndarray:
    """TP weights w_k, one per task, start at 0 -> [n_tasks]."""
    return jnp.zeros((n_tasks,), jnp.float32)


def tp_predict(w: jnp.ndarray, k) -> jnp.ndarray:
    """P_k = w_k (input = one-hot of the task)."""
    return indexing.take(w, k)


def tp_update(w: jnp.ndarray, k, outcome, lr, gate=1.0) -> jnp.ndarray:
    """Delta rule after the trial: w_k ← w_k + η (outcome - w_k)."""
    return indexing.add_at(w, k, gate * lr * (outcome - indexing.take(w, k)))


# --- SP / SAP: one sigmoid unit per task over RBF features (P_t = σ(w_k · a_t)) ------------------


def delta_rule_row(grid: rbf.RBFGrid, inputs: jnp.ndarray, preds: jnp.ndarray, steps, outcome) -> jnp.ndarray:
    """Σ_t (outcome - P_t) a_t over the trial's steps t < steps: the batched delta rule of SP/SAP
    after the trial, Δw_k = η Σ_t (outcome - P_t) a_t (§1.4 [D]), without its η.

    inputs [T, ndim] are the predictor inputs of each step (rows ≥ steps ignored), preds [T] the P_t.
    The weights are fixed during a trial, so recomputing a_t at the end gives the per-step terms.
    """
    used = jnp.arange(preds.shape[0]) < steps
    return rbf.weighted_activation_sum(grid, inputs, jnp.where(used, outcome - preds, 0.0))


def predictor_td_error(achieved, p_next, p_prev, terminal, gamma) -> jnp.ndarray:
    """δ_p = A_t + γ_p P_t - P_{t-1}, with P_t = 0 on a terminal step (§1.4)."""
    return achieved + gamma * jnp.where(terminal, 0.0, p_next) - p_prev


def trial_mean_error(preds: jnp.ndarray, steps, outcome) -> jnp.ndarray:
    """Mean over the trial's steps of |outcome - P_t|, preds [T] with rows ≥ steps ignored (§1.4)."""
    used = jnp.arange(preds.shape[0]) < steps
    return jnp.sum(jnp.where(used, jnp.abs(outcome - preds), 0.0)) / jnp.maximum(steps, 1)

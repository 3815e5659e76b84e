"""Predictors of goal achievement and the knowledge-based forward model (SPEC.md §1.4).

Competence-based predictors (TP, SP, SAP and their TD forms) output P ∈ [0, 1], the expectation
that the selected task is achieved before the trial's time-out; each task has its own weights.
KB predicts the next state and is shared by all tasks.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from imjax.core import indexing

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


# --- SP / SAP: one sigmoid unit per task over RBF features -------------------------------------


class TrialSums(NamedTuple):
    """What the delta rule needs of a trial, accumulated step by step (weights fixed in a trial).

    Δw = η Σ_t (outcome - P_t) a_t = η (outcome · Σ_t a_t - Σ_t P_t a_t).
    """

    feat: jnp.ndarray  # Σ_t a_t  [n_feat]
    pred_feat: jnp.ndarray  # Σ_t P_t a_t  [n_feat]
    pred: jnp.ndarray  # Σ_t P_t  []
    steps: jnp.ndarray  # number of steps  [] int32


def stepwise_init(n_tasks: int, n_feat: int) -> jnp.ndarray:
    """Per-task weights of SP/SAP, start at 0 -> [n_tasks, n_feat]."""
    return jnp.zeros((n_tasks, n_feat), jnp.float32)


def stepwise_predict(w: jnp.ndarray, k, feat: jnp.ndarray) -> jnp.ndarray:
    """P_t = σ(w_k · a_t)."""
    return jax.nn.sigmoid(w[k] @ feat)


def trial_sums_init(n_feat: int) -> TrialSums:
    return TrialSums(jnp.zeros((n_feat,), jnp.float32), jnp.zeros((n_feat,), jnp.float32),
                     jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))


def trial_sums_add(s: TrialSums, feat, p) -> TrialSums:
    return TrialSums(s.feat + feat, s.pred_feat + p * feat, s.pred + p, s.steps + 1)


def delta_rule_update(w: jnp.ndarray, k, sums: TrialSums, outcome, lr, gate=1.0) -> jnp.ndarray:
    """After the trial, for every step t: Δw_k = η (outcome - P_t) a_t, batched (§1.4, [D])."""
    return w.at[k].add(gate * lr * (outcome * sums.feat - sums.pred_feat))


def predictor_td_error(achieved, p_next, p_prev, terminal, gamma) -> jnp.ndarray:
    """δ_p = A_t + γ_p P_t - P_{t-1}, with P_t = 0 on a terminal step (§1.4)."""
    return achieved + gamma * jnp.where(terminal, 0.0, p_next) - p_prev


def trial_mean_error(sums: TrialSums, outcome) -> jnp.ndarray:
    """Mean over the trial's steps of |outcome - P_t| (outcome ∈ {0, 1}, P_t ∈ [0, 1]) (§1.4)."""
    n = jnp.maximum(sums.steps, 1).astype(jnp.float32)
    return jnp.where(outcome > 0.5, (n - sums.pred) / n, sums.pred / n)


# --- KB: forward model, two linear outputs, shared by all tasks --------------------------------


def kb_init(n_out: int, n_feat: int) -> jnp.ndarray:
    """KB weights, start at 0 -> [n_out, n_feat]."""
    return jnp.zeros((n_out, n_feat), jnp.float32)


def kb_predict(w: jnp.ndarray, feat: jnp.ndarray) -> jnp.ndarray:
    """Predicted next state (each joint scaled to [0, 1]) -> [n_out]."""
    return w @ feat


def kb_update(w: jnp.ndarray, feat, target, prediction, lr, gate=1.0) -> jnp.ndarray:
    """Delta rule each step: Δw = η (target - prediction) a."""
    return w + gate * lr * (target - prediction)[:, None] * feat[None, :]

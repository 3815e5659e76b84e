"""The chapter-4 predictors as interchangeable families with one interface (SPEC.md §1.4, §3.4).

A family fixes the shapes (static); within a family the learning rule (delta vs TD) is a traced
flag, so PE-SP, PEI-SP, PE-SP-TD and PEI-SP-TD share one compiled step. Interface:

- ``init()`` -> weights; ``trial_init(w, k)`` -> per-trial record;
- ``step(w, tr, k, q, dq, q_next, reached, timeout, p, gate)`` -> (w, tr), once per step;
- ``trial_end(w, tr, k, outcome, p, gate)`` -> (w, error, pe, prediction), once per trial, where
  error is e_i of the PEI history, pe the PE signal and prediction the logged predictor output.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp

from imjax.core import predictors, rbf, signals
from imjax.envs import arm2d


class PredictorParams(NamedTuple):
    """Traced numbers of a predictor."""

    lr: jnp.ndarray  # η, swept (§3.5)
    td_rule: jnp.ndarray  # bool: SP-TD / SAP-TD instead of the delta rule
    gamma: jnp.ndarray  # γ_p of the TD rule (0.99)


class Empty(NamedTuple):
    pass


_ZERO = jnp.zeros((), jnp.float32)


@dataclass(frozen=True)
class NoPredictor:
    """TD and RND conditions: no predictor."""

    name: str = "none"

    def init(self):
        return Empty()

    def trial_init(self, w, k):
        return Empty()

    def step(self, w, tr, k, q, dq, q_next, reached, timeout, p, gate):
        return w, tr

    def trial_end(self, w, tr, k, outcome, p, gate):
        return w, _ZERO, _ZERO, _ZERO


class TPTrial(NamedTuple):
    p_start: jnp.ndarray


@dataclass(frozen=True)
class TaskPredictor:
    """TP: one linear unit per task, predicted at trial start, delta rule after the trial."""

    n_tasks: int
    name: str = "tp"

    def init(self):
        return predictors.tp_init(self.n_tasks)

    def trial_init(self, w, k):
        return TPTrial(predictors.tp_predict(w, k))

    def step(self, w, tr, k, q, dq, q_next, reached, timeout, p, gate):
        return w, tr

    def trial_end(self, w, tr, k, outcome, p, gate):
        w = predictors.tp_update(w, k, outcome, p.lr, gate)
        error = jnp.abs(outcome - tr.p_start)
        return w, error, signals.competence_pe(outcome > 0.5, tr.p_start), tr.p_start


class StepTrial(NamedTuple):
    sums: predictors.TrialSums
    feat_prev: jnp.ndarray  # features of the previous step (TD rule)
    p_prev: jnp.ndarray
    p_last: jnp.ndarray  # prediction on the latest step (the reaching one at trial end)


@dataclass(frozen=True)
class StepwisePredictor:
    """SP (state) or SAP (state and executed command): sigmoid unit per task over RBF features."""

    n_tasks: int
    grid: rbf.RBFGrid
    with_action: bool
    name: str = "sp"

    def features(self, q, dq):
        x = jnp.concatenate([q, dq]) if self.with_action else q
        return rbf.activations(self.grid, x)

    def init(self):
        return predictors.stepwise_init(self.n_tasks, self.grid.n_units)

    def trial_init(self, w, k):
        n = self.grid.n_units
        return StepTrial(predictors.trial_sums_init(n), jnp.zeros((n,), jnp.float32), _ZERO, _ZERO)

    def step(self, w, tr, k, q, dq, q_next, reached, timeout, p, gate):
        feat = self.features(q, dq)
        pred = predictors.stepwise_predict(w, k, feat)
        # TD rule (§1.4): the previous step bootstraps from this one; this step is terminal when it
        # reaches the goal (A = 1) or times out (A = 0: the goal is no longer reachable in time) [D].
        has_prev = tr.sums.steps > 0
        delta_prev = jnp.where(has_prev, predictors.predictor_td_error(0.0, pred, tr.p_prev, False, p.gamma), 0.0)
        delta_end = jnp.where(reached | timeout,
                              predictors.predictor_td_error(reached.astype(jnp.float32), 0.0, pred, True, p.gamma), 0.0)
        sums = predictors.trial_sums_add(tr.sums, feat, pred)
        # Delta rule (§1.4): applied on the trial's last step from the trial sums. Both rules write
        # row k in one update, so each step costs a single row write of the weights.
        td = p.td_rule.astype(jnp.float32)
        ends = (reached | timeout).astype(jnp.float32)
        outcome = reached.astype(jnp.float32)
        row = (td * (delta_prev * tr.feat_prev + delta_end * feat)
               + (1.0 - td) * ends * (outcome * sums.feat - sums.pred_feat))
        w = w.at[k].add(gate * p.lr * row)
        return w, StepTrial(sums, feat, pred, pred)

    def trial_end(self, w, tr, k, outcome, p, gate):
        error = predictors.trial_mean_error(tr.sums, outcome)
        mean_p = tr.sums.pred / jnp.maximum(tr.sums.steps, 1)
        return w, error, signals.competence_pe(outcome > 0.5, tr.p_last), mean_p


class KBTrial(NamedTuple):
    error_sum: jnp.ndarray
    steps: jnp.ndarray


@dataclass(frozen=True)
class ForwardModel:
    """KB: predicts the next (α, β) scaled to [0, 1] from the SAP input; shared by all tasks."""

    grid: rbf.RBFGrid
    name: str = "kb"

    def init(self):
        return predictors.kb_init(2, self.grid.n_units)

    def trial_init(self, w, k):
        return KBTrial(_ZERO, jnp.zeros((), jnp.int32))

    def step(self, w, tr, k, q, dq, q_next, reached, timeout, p, gate):
        feat = rbf.activations(self.grid, jnp.concatenate([q, dq]))
        pred = predictors.kb_predict(w, feat)
        target = q_next / arm2d.JOINT_HI
        w = predictors.kb_update(w, feat, target, pred, p.lr, gate)
        error = jnp.mean(jnp.abs(pred - target))
        return w, KBTrial(tr.error_sum + error, tr.steps + 1)

    def trial_end(self, w, tr, k, outcome, p, gate):
        pe = tr.error_sum / jnp.maximum(tr.steps, 1)
        return w, pe, pe, pe


def make_family(name: str, n_tasks: int, state_grid: rbf.RBFGrid, state_action_grid: rbf.RBFGrid):
    """The predictor family by name: none, tp, sp, sap, kb."""
    if name == "none":
        return NoPredictor()
    if name == "tp":
        return TaskPredictor(n_tasks)
    if name == "sp":
        return StepwisePredictor(n_tasks, state_grid, with_action=False, name="sp")
    if name == "sap":
        return StepwisePredictor(n_tasks, state_action_grid, with_action=True, name="sap")
    if name == "kb":
        return ForwardModel(state_action_grid)
    raise ValueError(f"unknown predictor family {name!r}; known: none, tp, sp, sap, kb")

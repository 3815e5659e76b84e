"""The chapter-4 predictors behind one interface, with the kind as data (models.md §1.4, §3.4).

Every competence predictor (TP, SP, SAP and the TD forms) and the forward model KB is stored in
one per-replication weight array W [n_tasks, width] and addressed by rows:

- TP: row k, one weight (feature e_0), linear, delta rule after the trial;
- SP / SAP: row k, RBF features of the state (10×10, padded) or of state and command (10×10×5×5),
  sigmoid, delta rule after the trial or TD rule online (``td_rule``);
- KB: rows 0 and 1 (the two predicted joints), SAP features, linear, delta rule every step.

The kind of each replication is a traced number, so all chapter-4 conditions share one compiled
step; which kinds can occur (``kinds``) is static and sets the width (1 for TP only, 100 with SP,
2,500 with SAP or KB) so that a run without the wide predictors does not pay for them. Each step
reads and writes at most two rows of W, in one gather and one scatter.

Interface: ``init()`` -> W; ``trial_init(W, k)`` -> per-trial record; ``step(...)`` -> (W, record),
once per step; ``trial_end(...)`` -> (error, pe, prediction): e_i of the PEI history, the PE signal
and the logged predictor output (TP: P at trial start; SP/SAP: mean P_t; KB: mean error).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from imjax.core import indexing, predictors, rbf, signals
from imjax.envs import arm2d

KIND_NONE, KIND_TP, KIND_SP, KIND_SAP, KIND_KB = 0, 1, 2, 3, 4
KINDS = {"none": KIND_NONE, "tp": KIND_TP, "sp": KIND_SP, "sap": KIND_SAP, "kb": KIND_KB}


class PredictorParams(NamedTuple):
    """Traced numbers of a predictor."""

    kind: jnp.ndarray  # KIND_* (int32)
    lr: jnp.ndarray  # η, swept (§3.5)
    td_rule: jnp.ndarray  # bool: SP-TD / SAP-TD instead of the delta rule
    gamma: jnp.ndarray  # γ_p of the TD rule (0.99)


class PredictorTrial(NamedTuple):
    """What a trial keeps for its predictor: small per-step inputs, never feature vectors."""

    inputs: jnp.ndarray  # [max_steps, 4] predictor input (α, β, Δα, Δβ) of each step
    preds: jnp.ndarray  # [max_steps] P_t of each step (0 beyond the steps done)
    steps: jnp.ndarray  # steps done (int32)
    p_prev: jnp.ndarray  # prediction of the previous step (TD rule)
    p_last: jnp.ndarray  # prediction of the latest step: the reaching one at trial end (PE)
    p_start: jnp.ndarray  # TP: the start-of-trial prediction
    kb_error_sum: jnp.ndarray  # KB: Σ_t mean |prediction - next state|


_ZERO = jnp.zeros((), jnp.float32)


@dataclass(frozen=True)
class TaskPredictors:
    """All chapter-4 predictors in one weight array; ``kinds`` = the names that can occur."""

    n_tasks: int
    state_grid: rbf.RBFGrid
    state_action_grid: rbf.RBFGrid
    kinds: tuple[str, ...]
    max_steps: int = 20

    def __post_init__(self):
        unknown = set(self.kinds) - set(KINDS)
        if unknown:
            raise ValueError(f"unknown predictor kind(s) {sorted(unknown)}; known: {sorted(KINDS)}")
        if "kb" in self.kinds and self.n_tasks < 2:
            raise ValueError("KB needs at least 2 weight rows (n_tasks >= 2)")

    @property
    def wide(self) -> bool:
        return "sap" in self.kinds or "kb" in self.kinds

    @property
    def width(self) -> int:
        if self.wide:
            return self.state_action_grid.n_units
        return self.state_grid.n_units if "sp" in self.kinds else 1

    def features(self, kind, q, dq) -> jnp.ndarray:
        """The input of this replication's predictor, padded to the width [width]."""
        feat = jnp.zeros((self.width,), jnp.float32)
        if "tp" in self.kinds:
            feat = jnp.where(kind == KIND_TP, jax.nn.one_hot(0, self.width, dtype=jnp.float32), feat)
        if "sp" in self.kinds:
            sp = jnp.pad(rbf.activations(self.state_grid, q), (0, self.width - self.state_grid.n_units))
            feat = jnp.where(kind == KIND_SP, sp, feat)
        if self.wide:
            sap = rbf.activations(self.state_action_grid, jnp.concatenate([q, dq]))
            feat = jnp.where((kind == KIND_SAP) | (kind == KIND_KB), sap, feat)
        return feat

    def init(self) -> jnp.ndarray:
        """W [n_tasks, width], all 0 (§1.2 [D])."""
        return jnp.zeros((self.n_tasks, self.width), jnp.float32)

    def trial_init(self, w, k) -> PredictorTrial:
        t = self.max_steps
        return PredictorTrial(jnp.zeros((t, 4), jnp.float32), jnp.zeros((t,), jnp.float32),
                              jnp.zeros((), jnp.int32), _ZERO, _ZERO, w[k, 0], _ZERO)

    def _delta_rule_row(self, kind, inputs, preds, steps, outcome):
        """Σ_t (outcome - P_t) a_t of the trial for SP or SAP (0 for the other kinds)."""
        row = jnp.zeros((self.width,), jnp.float32)
        if "sp" in self.kinds:
            sp = predictors.delta_rule_row(self.state_grid, inputs[:, :2], preds, steps, outcome)
            row = jnp.where(kind == KIND_SP, jnp.pad(sp, (0, self.width - sp.shape[0])), row)
        if "sap" in self.kinds:
            sap = predictors.delta_rule_row(self.state_action_grid, inputs, preds, steps, outcome)
            row = jnp.where(kind == KIND_SAP, sap, row)
        return row

    def step(self, w, tr: PredictorTrial, k, q, dq, q_next, reached, timeout, p: PredictorParams, gate):
        """Predict for this step and learn what this step teaches (one row write of W, at most two)."""
        feat = self.features(p.kind, q, dq)
        is_kb = p.kind == KIND_KB
        rows = jnp.stack([jnp.where(is_kb, 0, k), jnp.where(is_kb, 1, k)])
        w_rows = w[rows]  # [2, width]
        y = w_rows @ feat  # [2]
        ends = (reached | timeout).astype(jnp.float32)
        outcome = reached.astype(jnp.float32)

        # SP / SAP (§1.4): P_t = σ(w_k · a_t). TD rule: the previous step bootstraps from this one;
        # this step is terminal when it reaches the goal (A = 1) or times out (A = 0: the goal can no
        # longer be reached in time) [D]. Delta rule: on the trial's last step, over all its steps.
        pred = jax.nn.sigmoid(y[0])
        t = tr.steps
        x = jnp.concatenate([q, dq])
        inputs = indexing.set_at(tr.inputs, t, x)
        preds = indexing.set_at(tr.preds, t, pred)
        has_prev = t > 0
        x_prev = indexing.take(tr.inputs, jnp.maximum(t - 1, 0))
        feat_prev = self.features(p.kind, x_prev[:2], x_prev[2:])
        delta_prev = jnp.where(has_prev, predictors.predictor_td_error(0.0, pred, tr.p_prev, False, p.gamma), 0.0)
        delta_end = ends * predictors.predictor_td_error(outcome, 0.0, pred, True, p.gamma)
        td = p.td_rule.astype(jnp.float32)
        stepwise_row = (td * (delta_prev * feat_prev + delta_end * feat)
                        + (1.0 - td) * ends * self._delta_rule_row(p.kind, inputs, preds, t + 1, outcome))
        # TP: w_k ← w_k + η (outcome - w_k) after the trial (feature e_0, so y_0 = w_k)
        tp_row = ends * predictors.delta_rule_increment(outcome, y[0], feat)
        # KB: Δw = η (target - prediction) a, every step, rows 0 and 1 = next α, β scaled to [0, 1]
        target = q_next / arm2d.JOINT_HI
        kb_rows = predictors.delta_rule_increment(target, y, feat)
        kb_error = jnp.mean(jnp.abs(y - target))

        zero_row = jnp.zeros_like(feat)
        first = jnp.select([p.kind == KIND_TP, (p.kind == KIND_SP) | (p.kind == KIND_SAP), is_kb],
                           [tp_row, stepwise_row, kb_rows[0]], zero_row)
        second = jnp.where(is_kb, kb_rows[1], zero_row)
        w = w.at[rows].add(gate * p.lr * jnp.stack([first, second]))
        record = PredictorTrial(inputs, preds, t + 1, pred, pred, tr.p_start, tr.kb_error_sum + kb_error)
        return w, record

    def trial_end(self, tr: PredictorTrial, outcome, p: PredictorParams):
        """(error e_i for PEI, PE signal, logged prediction) of the finished trial (§1.4)."""
        reached = outcome > 0.5
        steps = jnp.maximum(tr.steps, 1).astype(jnp.float32)
        stepwise = (predictors.trial_mean_error(tr.preds, tr.steps, outcome), signals.competence_pe(reached, tr.p_last),
                    jnp.sum(tr.preds) / steps)
        tp = (jnp.abs(outcome - tr.p_start), signals.competence_pe(reached, tr.p_start), tr.p_start)
        kb_pe = tr.kb_error_sum / steps
        kb = (kb_pe, kb_pe, kb_pe)
        is_stepwise = (p.kind == KIND_SP) | (p.kind == KIND_SAP)
        return tuple(jnp.select([p.kind == KIND_TP, is_stepwise, p.kind == KIND_KB], [a, b, c], 0.0)
                     for a, b, c in zip(tp, stepwise, kb))

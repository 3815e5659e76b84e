"""Chapter-4 coupled system: 8 actor-critic experts, one per task, and a task selector driven by
an IM signal (models.md §3.2-3.3), on the 2-D arm (§3.1).

A group may also carry user signals (core/user_signals.py, docs/add_a_signal.md): a replication whose signal is
SIGNAL_USER takes the value of the group's user function ``params.user_signal`` at the end of each trial.

One replication is a ``ReplicationState``; ``train_step`` advances it by one arm step with
auto-reset (a finished trial does its end-of-trial updates, draws the next task and resets the arm
in the same step). A replication that has done its trials of the segment idles, unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from imjax.core import actor_critic, indexing, rbf, selector, signals, user_signals
from imjax.envs import arm2d
from imjax.systems.predictor_families import PredictorParams, TaskPredictors

SIGNAL_PE, SIGNAL_PEI, SIGNAL_TD, SIGNAL_RND, SIGNAL_USER = 0, 1, 2, 3, 4

# Every step draws all its random numbers at once, U[0, 1) uniforms in these slots (the Pallas kernel
# draws the same slots one by one from the same Threefry stream): the motor noise of the two joints,
# then the next trial's own uniforms (its task, then its start candidates: α, β of candidate i).
STEP_NOISE = 0  # slots 0, 1
STEP_TRIAL = 2  # the trial's uniforms start here
TRIAL_TASK = 0  # within a trial's uniforms
TRIAL_START = 1  # candidate i: TRIAL_START + 2 i (α), TRIAL_START + 2 i + 1 (β)


@dataclass(frozen=True)
class ArmTaskSpec:
    """Static structure of the chapter-4 system (shapes and counts, fixed at trace time)."""

    n_tasks: int = 8
    max_steps: int = 20
    max_delta: float = 25.0
    state_grid: rbf.RBFGrid = rbf.RBFGrid((0.0, 0.0), (180.0, 180.0), (10, 10))
    state_action_grid: rbf.RBFGrid = rbf.RBFGrid(
        (0.0, 0.0, -25.0, -25.0), (180.0, 180.0, 25.0, 25.0), (10, 10, 5, 5))
    pei_window: int = 40
    start_candidates: int = 16


class SystemParams(NamedTuple):
    """Traced numbers of one replication (everything that may be swept)."""

    expert: actor_critic.ExpertParams
    noise: jnp.ndarray  # half-width of the uniform motor noise
    signal: jnp.ndarray  # SIGNAL_* (int32)
    tau: jnp.ndarray
    alpha: jnp.ndarray
    pei_mode: jnp.ndarray  # index into signals.PEI_MODES
    predictor: PredictorParams
    user_signal: Any = None  # int32 index into the group's user signals (SIGNAL_USER); None: a group without any
    user_params: Any = None  # [n] float32, that signal's parameters in its signature's order


class TrialState(NamedTuple):
    q: jnp.ndarray  # joint angles (deg) [2]
    task: jnp.ndarray  # int32
    t: jnp.ndarray  # steps done in this trial, int32
    td_sum: jnp.ndarray  # Σ δ over the trial (TD signal)
    pred: Any  # the predictors' per-trial record


class BlockStats(NamedTuple):
    """Training statistics of the current block (segment), per task."""

    selections: jnp.ndarray  # [n_tasks] int32
    successes: jnp.ndarray  # [n_tasks] int32
    signal_sum: jnp.ndarray  # [n_tasks]
    prediction_sum: jnp.ndarray  # [n_tasks]
    steps: jnp.ndarray  # int32


class ReplicationState(NamedTuple):
    key: jnp.ndarray  # raw key data (uint32), advanced every active step
    test_key: jnp.ndarray  # raw key data, fixed: test keys are fold_in(test_key, segment)
    experts: actor_critic.ExpertState  # stacked [n_tasks, ...]
    selector_q: jnp.ndarray  # [n_tasks]
    predictor: Any
    history: signals.ErrorHistory
    trial: TrialState
    trials_done: jnp.ndarray  # int32, trials finished in the current segment
    block: BlockStats
    outcomes: Any = None  # [n_tasks, 2T] attempt outcomes in the history's slots: groups with user signals only


def block_init(n_tasks: int) -> BlockStats:
    zi = jnp.zeros((n_tasks,), jnp.int32)
    zf = jnp.zeros((n_tasks,), jnp.float32)
    return BlockStats(zi, zi, zf, zf, jnp.zeros((), jnp.int32))


class CoupledArmSystem:
    """Builder of the pure functions of the chapter-4 system.

    kinds: the predictor kinds that can occur in the batch (none, tp, sp, sap, kb); static, it sets
    the width of the predictor weights. user: the user signals a replication of the group may use (static;
    one case each in the step's choice of signal).
    """

    def __init__(self, spec: ArmTaskSpec, kinds: tuple[str, ...], user: tuple[user_signals.UserSignal, ...] = ()):
        self.spec = spec
        self.user = tuple(user)
        self.predictors = TaskPredictors(spec.n_tasks, spec.state_grid, spec.state_action_grid, tuple(sorted(kinds)),
                                     spec.max_steps)

    # -- trials ------------------------------------------------------------------------------
    def _new_trial(self, u, layout: arm2d.ObjectLayout, selector_q, predictor, params: SystemParams):
        """Draw the next task and reset the arm from U[0, 1) samples u [1 + 2 * start_candidates]."""
        task = selector.draw_from_uniform(u[TRIAL_TASK], selector_q, params.tau, params.signal == SIGNAL_RND)
        q = arm2d.start_from_uniform(u[TRIAL_START:].reshape(-1, 2), indexing.take(layout.centres, task), layout.radius)
        return TrialState(q, task, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.float32),
                          self.predictors.trial_init(predictor, task))

    @property
    def _n_trial_uniforms(self) -> int:
        return TRIAL_START + 2 * self.spec.start_candidates

    def init(self, key: jax.Array, layout: arm2d.ObjectLayout, params: SystemParams) -> ReplicationState:
        """A fresh replication: all weights and values 0, the first trial drawn."""
        s = self.spec
        k_run, k_test, k_trial = jax.random.split(key, 3)
        experts = actor_critic.init(s.state_grid.n_units, 2, n_experts=s.n_tasks)
        q_sel = selector.init(s.n_tasks)
        predictor = self.predictors.init()
        return ReplicationState(
            key=jax.random.key_data(k_run), test_key=jax.random.key_data(k_test), experts=experts,
            selector_q=q_sel, predictor=predictor, history=signals.history_init(s.n_tasks, s.pei_window),
            trial=self._new_trial(jax.random.uniform(k_trial, (self._n_trial_uniforms,)), layout, q_sel,
                                  predictor, params),
            trials_done=jnp.zeros((), jnp.int32), block=block_init(s.n_tasks),
            outcomes=user_signals.outcomes_init(s.n_tasks, 2 * s.pei_window) if self.user else None)

    def train_step(self, st: ReplicationState, layout: arm2d.ObjectLayout, params: SystemParams,
                   trials_per_segment) -> ReplicationState:
        """One arm step of one replication, with learning and auto-reset (models.md §1.2-1.4, §3)."""
        s = self.spec
        active = st.trials_done < trials_per_segment
        gate = active.astype(jnp.float32)
        # all of this step's random numbers in one draw: motor noise, next task, start candidates
        key, k_step = jax.random.split(jax.random.wrap_key_data(st.key))
        u = jax.random.uniform(k_step, (STEP_TRIAL + self._n_trial_uniforms,))
        tr = st.trial
        k = tr.task

        # expert acts; the arm moves
        feat = rbf.activations(s.state_grid, tr.q)
        expert = actor_critic.select(st.experts, k)
        o = actor_critic.actor_output(expert, feat)
        o_noisy = actor_critic.noisy_command(o, params.noise * (2.0 * u[STEP_NOISE:STEP_NOISE + 2] - 1.0))
        dq = arm2d.command_to_delta(o_noisy, s.max_delta)
        q_next = arm2d.move(tr.q, dq)
        reached = arm2d.touches(q_next, indexing.take(layout.centres, k), layout.radius)
        t = tr.t + 1
        timeout = (~reached) & (t >= s.max_steps)
        done = reached | timeout

        # expert learns from this transition; at a time-out it bootstraps from V of the state reached
        feat_next = rbf.activations(s.state_grid, q_next)
        delta = actor_critic.td_error(reached.astype(jnp.float32), actor_critic.value(expert, feat),
                                      actor_critic.value(expert, feat_next), reached, params.expert.gamma)
        expert = actor_critic.update(expert, feat, o, o_noisy, delta, params.expert, gate)
        experts = actor_critic.put(st.experts, k, expert)

        predictor, pred_trial = self.predictors.step(st.predictor, tr.pred, k, tr.q, dq, q_next, reached,
                                                 timeout, params.predictor, gate)
        td_sum = tr.td_sum + delta

        # end of trial: predictor, PEI history, IM signal, selector
        end = done & active
        end_f = end.astype(jnp.float32)
        outcome = reached.astype(jnp.float32)
        error, pe, prediction = self.predictors.trial_end(pred_trial, outcome, params.predictor)
        uses_history = (params.signal == SIGNAL_PE) | (params.signal == SIGNAL_PEI)
        if self.user:
            uses_history = uses_history | (params.signal == SIGNAL_USER)
        history = signals.history_push(st.history, k, error, end & uses_history)
        signal = jnp.select(
            [params.signal == SIGNAL_PEI, params.signal == SIGNAL_TD, params.signal == SIGNAL_RND],
            [signals.pei(history, k, params.pei_mode), td_sum / t.astype(jnp.float32), 0.0], pe)
        outcomes = st.outcomes
        if self.user:
            outcomes = user_signals.outcomes_push(outcomes, st.history, k, outcome, end & uses_history)
            count = indexing.take(history.count, k)
            inputs = user_signals.SignalInputs(
                outcome, prediction, error, pe, td_sum, t, user_signals.newest_first(indexing.take(history.errors, k), count),
                user_signals.newest_first(indexing.take(outcomes, k), count), count)
            user_value = jnp.select([params.user_signal == j for j in range(len(self.user))],
                                    [u(inputs, params.user_params) for u in self.user], 0.0)
            signal = jnp.where(params.signal == SIGNAL_USER, user_value, signal)
        learns_selection = (params.signal != SIGNAL_RND).astype(jnp.float32)
        q_sel = selector.update(st.selector_q, k, signal, params.alpha, end_f * learns_selection)

        b = st.block
        one_k = jax.nn.one_hot(k, s.n_tasks, dtype=jnp.int32) * end.astype(jnp.int32)
        block = BlockStats(
            selections=b.selections + one_k,
            successes=b.successes + one_k * reached.astype(jnp.int32),
            signal_sum=b.signal_sum + one_k * signal,
            prediction_sum=b.prediction_sum + one_k * prediction,
            steps=b.steps + active.astype(jnp.int32))

        # next trial (auto-reset), or the same trial one step on; an idle replication stays as it was
        cont = TrialState(q_next, k, t, td_sum, pred_trial)
        fresh = self._new_trial(u[STEP_TRIAL:], layout, q_sel, predictor, params)
        trial = jax.tree.map(lambda a, b_: jnp.where(done, a, b_), fresh, cont)
        trial = jax.tree.map(lambda a, b_: jnp.where(active, a, b_), trial, tr)
        new_key = jnp.where(active, jax.random.key_data(key), st.key)
        return st._replace(key=new_key, experts=experts, selector_q=q_sel, predictor=predictor,
                           history=history, trial=trial, trials_done=st.trials_done + end.astype(jnp.int32),
                           block=block, outcomes=outcomes)

    # -- tests -------------------------------------------------------------------------------
    def test_success(self, experts: actor_critic.ExpertState, key: jax.Array, layout: arm2d.ObjectLayout,
                     params: SystemParams, trials_per_task: int) -> jnp.ndarray:
        """Test of every task with learning off, noise on (§3.5) -> success rate per task [n_tasks].

        trials_per_task trials of each task run in parallel (vmapped), each up to max_steps steps.
        """
        s = self.spec
        tasks = jnp.repeat(jnp.arange(s.n_tasks, dtype=jnp.int32), trials_per_task)
        keys = jax.random.split(key, tasks.shape[0])
        reached = jax.vmap(lambda kk, task: run_test_trial(s, experts, kk, task, layout, params.noise))(keys, tasks)
        return jnp.mean(reached.reshape(s.n_tasks, trials_per_task).astype(jnp.float32), axis=1)


def run_test_trial(spec: ArmTaskSpec, experts: actor_critic.ExpertState, key, task, layout, noise):
    """One test trial of the expert of `task` from a random non-touching start: True if reached."""
    u = jax.random.uniform(key, (spec.start_candidates + spec.max_steps, 2))
    q0 = arm2d.start_from_uniform(u[:spec.start_candidates], indexing.take(layout.centres, task), layout.radius)
    expert = actor_critic.select(experts, task)

    def body(carry, u_noise):
        q, reached = carry
        o = actor_critic.actor_output(expert, rbf.activations(spec.state_grid, q))
        o_noisy = actor_critic.noisy_command(o, noise * (2.0 * u_noise - 1.0))
        q_next = jnp.where(reached, q, arm2d.move(q, arm2d.command_to_delta(o_noisy, spec.max_delta)))
        return (q_next, reached | arm2d.touches(q_next, indexing.take(layout.centres, task), layout.radius)), None

    (_, reached), _ = jax.lax.scan(body, (q0, jnp.array(False)), u[spec.start_candidates:])
    return reached

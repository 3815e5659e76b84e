"""Chapter-5 systems on the iCub: decoupled goal and expert selection (models.md §4.2-4.3).

DS (3 levels): a goal selector driven by TP-PEI picks one of the goals (one per sphere); that goal's
expert selector (2 × experts_per_arm units: the first half right-arm experts, the second left-arm)
picks the expert, reinforced by the trial's success; the expert moves its arm. CS (2 levels): the
goal selector only; goal g owns expert g, whose arm is fixed by the sphere's side. Experts: 625-unit
RBF of the arm's 4 joint angles, 4 sigmoid outputs, the motor noise of §1.5. One ``train_step`` is
one 0.05 s control step with auto-reset: a trial that ends does its updates, draws the next
goal/expert and resets the arm. What counts as achieving the goal, and what ends a trial, is the
system's ``outcome`` (default ``touch_outcome``: touching the selected sphere, §4.1; GRAIL's goal
matching, §5.3, plugs in here).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import actor_critic, indexing, predictors, rbf, selector, signals
from imjax.envs import icub_reach

N_JOINTS = icub_reach.N_ARM_JOINTS


@dataclass(frozen=True)
class GoalExpertSpec:
    """Static structure: which system, counts, grids, time-out."""

    goal_arms: tuple[int, ...]  # each goal's sphere's same-side arm (WorldParams.same_side_arms): the CS map
    max_steps: int  # time-out of a trial (§4.1)
    pei_window: int  # T of TP-PEI (§1.4)
    decoupled: bool = True  # DS (True) or CS (False)
    experts_per_arm: int = 4  # DS: 4 (§4.2; GRAIL's 16 and 32 experts: 8 and 16)
    grid_size: int = 5  # RBF units per joint (§4.2: 5 × 5 × 5 × 5)
    start_candidates: int = 4  # [D] rejection draws for a start touching no sphere (computed every step)

    @property
    def n_goals(self) -> int:
        return len(self.goal_arms)

    @property
    def n_experts(self) -> int:
        return 2 * self.experts_per_arm if self.decoupled else self.n_goals

    def expert_arms(self) -> np.ndarray:
        """Arm of each expert: DS the first experts_per_arm right, the rest left; CS the goal's side."""
        if self.decoupled:
            return np.repeat(np.arange(2), self.experts_per_arm).astype(np.int32)
        return np.asarray(self.goal_arms, np.int32)


def touch_outcome(touches, arm, goal):
    """(achieved, trial ends) of a step for DS and CS (§4.1): the active arm's fingertip inside the
    selected sphere; touches [2, n_spheres] of the step's new configuration."""
    reached = touches[arm, goal]
    return reached, reached


class GoalExpertParams(NamedTuple):
    """Traced numbers (models.md §4.2, §1.5)."""

    expert: actor_critic.ExpertParams
    tau_goal: jnp.ndarray
    alpha_goal: jnp.ndarray
    tau_expert: jnp.ndarray
    alpha_expert: jnp.ndarray
    predictor_lr: jnp.ndarray
    noise_scale: jnp.ndarray  # S
    noise_smoothing: jnp.ndarray  # 0.08
    competence_smoothing: jnp.ndarray  # 0.0005
    spheres: jnp.ndarray | None = None  # [n_goals, 3] sphere centres per replication (None: the world's)


class Trial(NamedTuple):
    goal: jnp.ndarray  # int32
    expert: jnp.ndarray  # int32
    t: jnp.ndarray  # steps done
    noise: jnp.ndarray  # [4] the expert's noise n (§1.5), 0 at trial start
    p_start: jnp.ndarray  # TP prediction at trial start


class Block(NamedTuple):
    """Per-segment record: one entry per training trial (in order) plus step count."""

    goal: jnp.ndarray  # [trials_per_segment] int32
    expert: jnp.ndarray  # [trials_per_segment] int32
    success: jnp.ndarray  # [trials_per_segment] int32
    steps: jnp.ndarray  # [trials_per_segment] int32 (steps of each trial)
    signal: jnp.ndarray  # [trials_per_segment] PEI of the goal after the trial
    active_steps: jnp.ndarray  # int32


class GoalExpertState(NamedTuple):
    key: jnp.ndarray
    test_key: jnp.ndarray
    arms: icub_reach.ArmsState
    experts: actor_critic.ExpertState  # [n_experts, ...]
    competence: jnp.ndarray  # d_e [n_experts] (§1.5)
    goal_q: jnp.ndarray  # [n_goals]
    expert_q: jnp.ndarray  # [n_goals, n_experts] (unused by CS)
    tp: jnp.ndarray  # TP weights [n_goals]
    history: signals.ErrorHistory
    trial: Trial
    trials_done: jnp.ndarray
    block: Block


class GoalExpertSystem:
    """Builder of the pure functions of DS or CS on the iCub world."""

    def __init__(self, spec: GoalExpertSpec, world: icub_reach.ICubReach, trials_per_segment: int,
                 outcome=touch_outcome):
        if spec.n_goals != world.params.n_spheres:
            raise ValueError(f"{spec.n_goals} goals for {world.params.n_spheres} spheres")
        self.spec = spec
        self.world = world
        self.tps = trials_per_segment
        self.outcome = outcome
        lo, hi = np.asarray(world.lo[:N_JOINTS]), np.asarray(world.hi[:N_JOINTS])
        if not np.allclose(lo, np.asarray(world.lo[N_JOINTS:])) or not np.allclose(hi, np.asarray(world.hi[N_JOINTS:])):
            raise ValueError("the two arms' joint ranges differ: one RBF grid cannot serve both")
        self.grid = rbf.RBFGrid(tuple(map(float, lo)), tuple(map(float, hi)), (spec.grid_size,) * N_JOINTS)
        self.expert_arms = jnp.asarray(spec.expert_arms())

    # -- pieces ------------------------------------------------------------------------------
    def arm_angles(self, q, arm) -> jnp.ndarray:
        return jnp.where(arm == icub_reach.RIGHT, q[:N_JOINTS], q[N_JOINTS:])

    def _draw_expert(self, u, expert_q, goal, params):
        if not self.spec.decoupled:
            return goal
        return selector.draw_from_uniform(u, indexing.take(expert_q, goal), params.tau_expert)

    def _start_candidates(self, key):
        """The start candidates of the trial drawn from `key` (its third subkey, see _new_trial)."""
        return self.world.start_candidates(jax.random.split(key, 3)[2], self.spec.start_candidates)

    def _new_trial(self, key, arms, goal_q, expert_q, tp, params, start=None):
        """Goal, expert and start of a new trial. start: (candidates, their touches) if the caller has
        them (train_step tests them in the same kinematics call as its step's touch)."""
        k_goal, k_expert, _ = jax.random.split(key, 3)
        goal = selector.draw(k_goal, goal_q, params.tau_goal)
        expert = self._draw_expert(jax.random.uniform(k_expert), expert_q, goal, params)
        if start is None:
            cands = self._start_candidates(key)
            start = (cands, jax.vmap(lambda c: self.world.touching(c, params.spheres))(cands))
        arms = self.world.start_from_candidates(*start, arms, indexing.take(self.expert_arms, expert))
        return arms, Trial(goal, expert, jnp.zeros((), jnp.int32), jnp.zeros((N_JOINTS,), jnp.float32),
                           predictors.tp_predict(tp, goal))

    def _noise_step(self, key, noise, competence, expert, params):
        """n ← n + 0.08 (N(0, S_e) - n), S_e = S (1 - d_e) (§1.5)."""
        sd = params.noise_scale * (1.0 - indexing.take(competence, expert))
        return noise + params.noise_smoothing * (sd * jax.random.normal(key, (N_JOINTS,)) - noise)

    def _act(self, key, arms, trial, experts, competence, params):
        """(features, o, o_noisy, new noise, new arms) of one control step of the trial's expert."""
        arm = indexing.take(self.expert_arms, trial.expert)
        feat = rbf.activations(self.grid, self.arm_angles(arms.q, arm))
        expert = actor_critic.select(experts, trial.expert)
        o = actor_critic.actor_output(expert, feat)
        noise = self._noise_step(key, trial.noise, competence, trial.expert, params)
        o_noisy = actor_critic.noisy_command(o, noise)
        return arm, feat, expert, o, o_noisy, noise, self.world.step(arms, arm, o_noisy)

    # -- replication -------------------------------------------------------------------------
    def init(self, key, params: GoalExpertParams) -> GoalExpertState:
        s = self.spec
        k_run, k_test, k_trial = jax.random.split(key, 3)
        q0 = (self.world.lo + self.world.hi) / 2.0  # [D] both arms start mid-range
        arms = icub_reach.ArmsState(q0, jnp.zeros_like(q0))
        goal_q = selector.init(s.n_goals)
        expert_q = jnp.zeros((s.n_goals, s.n_experts), jnp.float32)
        tp = predictors.tp_init(s.n_goals)
        arms, trial = self._new_trial(k_trial, arms, goal_q, expert_q, tp, params)
        return GoalExpertState(
            key=jax.random.key_data(k_run), test_key=jax.random.key_data(k_test), arms=arms,
            experts=actor_critic.init(self.grid.n_units, N_JOINTS, n_experts=s.n_experts),
            competence=jnp.zeros((s.n_experts,), jnp.float32), goal_q=goal_q, expert_q=expert_q, tp=tp,
            history=signals.history_init(s.n_goals, s.pei_window), trial=trial,
            trials_done=jnp.zeros((), jnp.int32), block=self.block_init())

    def block_init(self) -> Block:
        zi = jnp.zeros((self.tps,), jnp.int32)
        return Block(zi, zi, zi, zi, jnp.zeros((self.tps,), jnp.float32), jnp.zeros((), jnp.int32))

    def train_step(self, st: GoalExpertState, params: GoalExpertParams) -> GoalExpertState:
        """One control step with learning and auto-reset (models.md §1.2-1.5, §4.2-4.3)."""
        s = self.spec
        active = st.trials_done < self.tps
        gate = active.astype(jnp.float32)
        key, k_noise, k_next = jax.random.split(jax.random.wrap_key_data(st.key), 3)
        tr = st.trial
        arm, feat, expert, o, o_noisy, noise, arms_next = self._act(k_noise, st.arms, tr, st.experts, st.competence,
                                                                    params)
        # one kinematics call: this step's fingertips and the next trial's start candidates
        cands = self._start_candidates(k_next)
        touches = jax.vmap(lambda c: self.world.touching(c, params.spheres))(jnp.concatenate([arms_next.q[None], cands]))
        reached, ends = self.outcome(touches[0], arm, tr.goal)
        t = tr.t + 1
        timeout = (~ends) & (t >= s.max_steps)
        done = ends | timeout
        feat_next = rbf.activations(self.grid, self.arm_angles(arms_next.q, arm))
        delta = actor_critic.td_error(reached.astype(jnp.float32), actor_critic.value(expert, feat),
                                      actor_critic.value(expert, feat_next), ends, params.expert.gamma)
        experts = actor_critic.put(st.experts, tr.expert,
                                   actor_critic.update(expert, feat, o, o_noisy, delta, params.expert, gate))

        # end of trial: TP-PEI for the goal selector, success for the expert selector and d_e
        end = done & active
        end_f = end.astype(jnp.float32)
        outcome = reached.astype(jnp.float32)
        history = signals.history_push(st.history, tr.goal, jnp.abs(outcome - tr.p_start), end)
        pei = signals.pei(history, tr.goal, 0)
        tp = predictors.tp_update(st.tp, tr.goal, outcome, params.predictor_lr, end_f)
        goal_q = selector.update(st.goal_q, tr.goal, pei, params.alpha_goal, end_f)
        row = selector.update(indexing.take(st.expert_q, tr.goal), tr.expert, outcome, params.alpha_expert,
                              end_f * float(s.decoupled))
        expert_q = indexing.set_at(st.expert_q, tr.goal, row)
        competence = indexing.add_at(st.competence, tr.expert, end_f * params.competence_smoothing
                                     * (outcome - indexing.take(st.competence, tr.expert)))
        b = st.block
        slot = (jnp.arange(self.tps) == st.trials_done) & end
        block = Block(goal=jnp.where(slot, tr.goal, b.goal), expert=jnp.where(slot, tr.expert, b.expert),
                      success=jnp.where(slot, reached.astype(jnp.int32), b.success),
                      steps=jnp.where(slot, t, b.steps), signal=jnp.where(slot, pei, b.signal),
                      active_steps=b.active_steps + active.astype(jnp.int32))

        fresh_arms, fresh = self._new_trial(k_next, arms_next, goal_q, expert_q, tp, params, (cands, touches[1:]))
        cont = Trial(tr.goal, tr.expert, t, noise, tr.p_start)
        trial = jax.tree.map(lambda a, c: jnp.where(done, a, c), fresh, cont)
        arms = jax.tree.map(lambda a, c: jnp.where(done, a, c), fresh_arms, arms_next)
        # an idle replication stays as it was
        keep = lambda new, old: jax.tree.map(lambda a, c: jnp.where(active, a, c), new, old)  # noqa: E731
        return st._replace(key=jnp.where(active, jax.random.key_data(key), st.key), arms=keep(arms, st.arms),
                           experts=experts, competence=competence, goal_q=goal_q, expert_q=expert_q, tp=tp,
                           history=history, trial=keep(trial, tr), trials_done=st.trials_done + end.astype(jnp.int32),
                           block=block)

    # -- test --------------------------------------------------------------------------------
    def test_success(self, st: GoalExpertState, key, params: GoalExpertParams, trials_per_goal: int) -> jnp.ndarray:
        """Success rate per goal [n_goals]: trials_per_goal trials of each goal in parallel, learning
        off; the expert is drawn by the goal's expert selector (DS) [D], noise as in training [D]."""
        s = self.spec
        goals = jnp.repeat(jnp.arange(s.n_goals, dtype=jnp.int32), trials_per_goal)
        keys = jax.random.split(key, goals.shape[0])

        def start(k, goal):
            k_expert, k_start, k_run = jax.random.split(k, 3)
            expert = self._draw_expert(jax.random.uniform(k_expert), st.expert_q, goal, params)
            arms = self.world.random_arm_start(k_start, st.arms, indexing.take(self.expert_arms, expert),
                                               self.spec.start_candidates, params.spheres)
            trial = Trial(goal, expert, jnp.zeros((), jnp.int32), jnp.zeros((N_JOINTS,), jnp.float32),
                          jnp.zeros(()))
            return (arms, trial, jnp.array(False), jax.random.key_data(k_run))

        carry = jax.vmap(start)(keys, goals)

        def step_one(c):
            arms, trial, reached, kd = c
            k, k_noise = jax.random.split(jax.random.wrap_key_data(kd))
            arm, _, _, _, _, noise, arms_next = self._act(k_noise, arms, trial, st.experts, st.competence, params)
            going = (~reached) & (trial.t < s.max_steps)
            hit = self.world.touching(arms_next.q, params.spheres)[arm, trial.goal]
            arms = jax.tree.map(lambda a, b: jnp.where(going, a, b), arms_next, arms)
            trial = trial._replace(t=trial.t + going.astype(jnp.int32), noise=jnp.where(going, noise, trial.noise))
            return arms, trial, reached | (going & hit), jax.random.key_data(k)

        def cond(c):
            _, trial, reached, _ = c
            return jnp.any((~reached) & (trial.t < s.max_steps))

        _, _, reached, _ = jax.lax.while_loop(cond, jax.vmap(step_one), carry)
        return jnp.mean(reached.reshape(s.n_goals, trials_per_goal).astype(jnp.float32), axis=1)

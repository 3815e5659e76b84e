"""Chapter-5 systems on the iCub: decoupled goal and expert selection (models.md §4.2-4.3).

DS (3 levels): a goal selector driven by TP-PEI picks one of the goals (one per sphere); that goal's
expert selector (2 × experts_per_arm units: the first half right-arm experts, the second left-arm)
picks the expert, reinforced by the trial's success; the expert moves its arm. CS (2 levels): the
goal selector only; goal g owns expert g, whose arm is fixed by the sphere's side. Experts: 625-unit
RBF of the arm's 4 joint angles, 4 sigmoid outputs, the motor noise of §1.5. One ``train_step`` is
one 0.05 s control step with auto-reset: a trial that ends does its updates, draws the next
goal/expert and resets the arm. Where the goals come from, what counts as achieving one and what ends a
trial is the system's ``goals`` (a ``Goals``): ``TouchGoals`` for chapter 5's DS and CS (one goal per sphere,
achieved by touching it, §4.1), systems/grail.EventGoals in chapter 6 (GRAIL's goals formed from the eye's
events, §5.2-5.3; DS's and CS's given). A replication's ``Variant`` (in its params) says which system it is
inside the spec's shapes, so that systems of different sizes run as one vmapped group.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import actor_critic, backend, indexing, predictors, rbf, replications, selector, signals
from imjax.envs import icub_reach

N_JOINTS = icub_reach.N_ARM_JOINTS
EXPERTS_PER_ARM = 4  # DS's experts per arm (§4.2: 4 + 4)
# speed only (the same arrays): a trial's end (its updates of the selectors, TP, PEI history, d_e and the
# block, and the next trial's draw with its start candidates' kinematics) computed only in steps where some
# replication's trial ends (replications.if_any_replication); None: on where JAX's default backend is the CPU,
# off elsewhere (core/backend.cpu_default, the rule of grail.QUIET_STEP_SKIP too). `imjax bench ch6` times both.
TRIAL_END_SKIP: bool | None = None


@dataclass(frozen=True)
class GoalExpertSpec:
    """Static structure: which system, counts, grids, time-out."""

    goal_arms: tuple[int, ...]  # each goal's sphere's same-side arm (WorldParams.same_side_arms): the CS map
    max_steps: int  # time-out of a trial (§4.1)
    pei_window: int  # T of TP-PEI (§1.4)
    decoupled: bool = True  # DS (True) or CS (False)
    experts_per_arm: int = EXPERTS_PER_ARM  # GRAIL's 16 and 32 experts: 8 and 16 (§5.5)
    grid_size: int = 5  # RBF units per joint (§4.2: 5 × 5 × 5 × 5)
    start_candidates: int = 4  # [D] rejection draws for a start touching no sphere (computed every step)
    goal_units: int = 0  # goal-selector units; 0: one per sphere (DS, CS); GRAIL: its IR-V units (§5.4)
    signal: str = "PEI"  # the goal selector's IM signal: TP-PEI (§4.2) or TP-PE (§5.5, exp. 3)

    def __post_init__(self):
        if self.signal not in ("PEI", "PE"):
            raise ValueError(f"signal must be 'PEI' or 'PE', got {self.signal!r}")
        if self.goal_units and not self.decoupled:
            raise ValueError("CS maps each sphere's goal to its own expert: goal_units must be 0")

    @property
    def n_goals(self) -> int:
        return self.goal_units or len(self.goal_arms)

    @property
    def n_experts(self) -> int:
        return 2 * self.experts_per_arm if self.decoupled else self.n_goals

    def expert_arms(self) -> np.ndarray:
        """Arm of each expert: DS the first experts_per_arm right, the rest left; CS the goal's side."""
        if self.decoupled:
            return np.repeat(np.arange(2), self.experts_per_arm).astype(np.int32)
        return np.asarray(self.goal_arms, np.int32)

    def variant(self) -> Variant:
        """The spec's own system as a Variant: every goal unit and expert taking part."""
        return Variant(goal_mask=np.ones(self.n_goals, bool), expert_mask=np.ones(self.n_experts, bool),
                       expert_arms=self.expert_arms(), decoupled=np.bool_(self.decoupled),
                       pe_signal=np.bool_(self.signal == "PE"), given_goals=np.bool_(True), roles_swapped=np.bool_(False))

    def variant_of(self, goal_units: int, experts_per_arm: int, decoupled: bool, signal: str,
                   given_goals: bool) -> Variant:
        """A smaller system inside this spec's shapes (its goal units the first `goal_units`; DS/GRAIL its
        experts the first experts_per_arm of each arm's half; CS expert g the goal's own, on the goal's
        side), so that systems of different sizes run as one vmapped group (chapter 6, exp. 1)."""
        if not self.decoupled:
            raise ValueError("a padded group's spec must be decoupled (2 × experts_per_arm experts)")
        if goal_units > self.n_goals or experts_per_arm > self.experts_per_arm:
            raise ValueError(f"{goal_units} goals × {experts_per_arm} experts per arm do not fit "
                             f"{self.n_goals} × {self.experts_per_arm}")
        e = np.arange(self.n_experts)
        if decoupled:
            expert_mask, arms = e % self.experts_per_arm < experts_per_arm, e // self.experts_per_arm
        else:
            if goal_units > self.n_experts:
                raise ValueError(f"CS needs one expert per goal: {goal_units} > {self.n_experts}")
            expert_mask = e < goal_units
            arms = np.where(expert_mask, np.resize(np.asarray(self.goal_arms), self.n_experts), 0)
        return Variant(goal_mask=np.arange(self.n_goals) < goal_units, expert_mask=expert_mask,
                       expert_arms=arms.astype(np.int32), decoupled=np.bool_(decoupled),
                       pe_signal=np.bool_(signal == "PE"), given_goals=np.bool_(given_goals),
                       roles_swapped=np.bool_(False))


class Variant(NamedTuple):
    """Per-replication (traced) settings of a system inside its group's shapes (GoalExpertSpec.variant_of):
    which goal units and experts take part, each expert's arm, DS/GRAIL (decoupled) or CS, the goal
    selector's signal (TP-PE or TP-PEI) and whether the goals are given (DS, CS: one per sphere, achieved by
    touching it) or formed from events (GRAIL; systems/grail.EventGoals)."""

    goal_mask: Any  # [n_goals] bool
    expert_mask: Any  # [n_experts] bool
    expert_arms: Any  # [n_experts] int32
    decoupled: Any  # bool
    pe_signal: Any  # bool
    given_goals: Any  # bool
    roles_swapped: Any  # bool: the two spheres of the goals' counterbalanced pair swap schedules (§5.5 exp. 3)


class Goals(Protocol):
    """Where a system's goals come from: what it keeps (``memory``, a pytree per replication), what
    achieves the selected goal in a step and ends the trial, and which goal a test of each sphere
    selects. Chapter 5's DS and CS: ``TouchGoals``; chapter 6: systems/grail.EventGoals."""

    def init(self, key: jax.Array, n_goals: int, variant: Variant | None) -> Any:
        """The memory of a fresh replication (variant: the replication's system in a padded group, None where
        its params name none: the goals' own system, e.g. GRAIL for EventGoals)."""

    def learns(self, memory, goal) -> jnp.ndarray:
        """Whether a trial of `goal` learns (levels 2-4) and draws its expert from the goal's selector
        (else uniformly, §5.4: before a goal is formed only exploration happens)."""

    def step(self, memory, touches, arm, goal, key, active) -> tuple:
        """(achieved, trial ends, memory, record) of a control step: touches [2, n_spheres] of the step's
        new configuration, arm the moving arm; record: the trial's entries if it ends here (trial_record).
        An idle replication (active False) gets its memory back unchanged: train_step does not select over
        the memory, which in GRAIL is ~100,000 floats a replication (a pass over it every step)."""

    def trial_record(self, n: int) -> dict:
        """An empty per-trial record of n trials (the block's ``record``)."""

    def next_trial(self, memory, end) -> Any:
        """The memory when a trial ends (end True) and the next begins; end False: memory unchanged."""

    def test_goals(self, memory) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(goal unit, valid) per sphere [n_spheres]: the goal a test of the sphere selects; a sphere
        with no valid goal scores 0."""

    def test_step(self, memory, touches, arm, sphere) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(success, trial ends) of a test step aimed at `sphere`."""

    def summary(self, memory) -> dict:
        """What a segment records of the memory at its end."""


@dataclass(frozen=True)
class TouchGoals:
    """DS and CS of chapter 5 (§4.1): goal g is touching sphere g with the moving arm's fingertip, and only
    that ends the trial (in chapter 6, where a touch of any sphere ends it, DS and CS are given goals of
    systems/grail.EventGoals)."""

    def init(self, key, n_goals, variant):
        return ()

    def learns(self, memory, goal):
        return jnp.array(True)

    def step(self, memory, touches, arm, goal, key, active):
        touched = touches[arm]
        reached = touched[goal]
        return reached, reached, memory, {}

    def trial_record(self, n):
        return {}

    def next_trial(self, memory, end):
        return memory

    def test_goals(self, memory):
        return None

    def test_step(self, memory, touches, arm, sphere):
        touched = touches[arm]
        return touched[sphere], touched[sphere]

    def summary(self, memory):
        return {}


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
    pei_mode: jnp.ndarray | None = None  # int32 index in signals.PEI_MODES (§1.4 [D]; None: 0, "abs")
    variant: Variant | None = None  # the replication's system inside the group's shapes (None: the spec's)


class Trial(NamedTuple):
    goal: jnp.ndarray  # int32
    expert: jnp.ndarray  # int32
    t: jnp.ndarray  # steps done
    noise: jnp.ndarray  # [4] the expert's noise n (§1.5), 0 at trial start
    p_start: jnp.ndarray  # TP prediction at trial start
    learns: jnp.ndarray  # bool: levels 2-4 learn from this trial (Goals.learns)


class Block(NamedTuple):
    """Per-segment record: one entry per training trial (in order) plus step count."""

    goal: jnp.ndarray  # [trials_per_segment] int32
    expert: jnp.ndarray  # [trials_per_segment] int32
    success: jnp.ndarray  # [trials_per_segment] int32
    steps: jnp.ndarray  # [trials_per_segment] int32 (steps of each trial)
    signal: jnp.ndarray  # [trials_per_segment] PEI of the goal after the trial
    active_steps: jnp.ndarray  # int32
    record: dict  # the goals' own per-trial entries (Goals.trial_record)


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
    memory: Any  # the goals' memory (Goals.init): () for DS and CS


class GoalExpertSystem:
    """Builder of the pure functions of DS or CS on the iCub world."""

    def __init__(self, spec: GoalExpertSpec, world: icub_reach.ICubReach, trials_per_segment: int,
                 goals: Goals = TouchGoals()):
        if isinstance(goals, TouchGoals) and spec.n_goals != world.params.n_spheres:
            raise ValueError(f"{spec.n_goals} goals for {world.params.n_spheres} spheres")
        self.spec = spec
        self.world = world
        self.tps = trials_per_segment
        self.goals = goals
        lo, hi = np.asarray(world.lo[:N_JOINTS]), np.asarray(world.hi[:N_JOINTS])
        if not np.allclose(lo, np.asarray(world.lo[N_JOINTS:])) or not np.allclose(hi, np.asarray(world.hi[N_JOINTS:])):
            raise ValueError("the two arms' joint ranges differ: one RBF grid cannot serve both")
        self.grid = rbf.RBFGrid(tuple(map(float, lo)), tuple(map(float, hi)), (spec.grid_size,) * N_JOINTS)
        self.own_variant = spec.variant()
        self.trial_end_skip = backend.cpu_default(TRIAL_END_SKIP)

    def variant(self, params: GoalExpertParams) -> Variant:
        """The replication's system (params.variant, else the spec's own)."""
        return self.own_variant if params.variant is None else params.variant

    # -- pieces ------------------------------------------------------------------------------
    def arm_angles(self, q, arm) -> jnp.ndarray:
        return jnp.where(arm == icub_reach.RIGHT, q[:N_JOINTS], q[N_JOINTS:])

    def _draw_expert(self, u, expert_q, goal, params, learns=True):
        """CS: the goal's own expert; DS: from the goal's expert selector, or uniformly where the goal
        does not learn (Goals.learns)."""
        v = self.variant(params)
        drawn = selector.draw_from_uniform(u, indexing.take(expert_q, goal), params.tau_expert, uniform=~learns,
                                           mask=v.expert_mask)
        return jnp.where(v.decoupled, drawn, goal).astype(jnp.int32)

    def _start_candidates(self, key):
        """The start candidates of the trial drawn from `key` (its third subkey, see _new_trial)."""
        return self.world.start_candidates(jax.random.split(key, 3)[2], self.spec.start_candidates)

    def _new_trial(self, key, arms, goal_q, expert_q, tp, params, start=None, memory=()):
        """Goal, expert and start of a new trial. start: (candidates, their touches) if the caller has
        them (train_step tests them in the same kinematics call as its step's touch)."""
        k_goal, k_expert, _ = jax.random.split(key, 3)
        goal = selector.draw(k_goal, goal_q, params.tau_goal, mask=self.variant(params).goal_mask)
        learns = self.goals.learns(memory, goal)
        expert = self._draw_expert(jax.random.uniform(k_expert), expert_q, goal, params, learns)
        if start is None:
            cands = self._start_candidates(key)
            start = (cands, jax.vmap(lambda c: self.world.touching(c, params.spheres))(cands))
        arms = self.world.start_from_candidates(*start, arms, indexing.take(self.variant(params).expert_arms, expert))
        return arms, Trial(goal, expert, jnp.zeros((), jnp.int32), jnp.zeros((N_JOINTS,), jnp.float32),
                           predictors.tp_predict(tp, goal), learns)

    def _noise_step(self, key, noise, competence, expert, params):
        """n ← n + 0.08 (N(0, S_e) - n), S_e = S (1 - d_e) (§1.5)."""
        sd = params.noise_scale * (1.0 - indexing.take(competence, expert))
        return noise + params.noise_smoothing * (sd * jax.random.normal(key, (N_JOINTS,)) - noise)

    def _act(self, key, arms, trial, experts, competence, params):
        """(features, o, o_noisy, new noise, new arms) of one control step of the trial's expert."""
        arm = indexing.take(self.variant(params).expert_arms, trial.expert)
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
        memory = self.goals.init(jax.random.fold_in(key, 3), s.n_goals, params.variant)
        arms, trial = self._new_trial(k_trial, arms, goal_q, expert_q, tp, params, memory=memory)
        return GoalExpertState(
            key=jax.random.key_data(k_run), test_key=jax.random.key_data(k_test), arms=arms,
            experts=actor_critic.init(self.grid.n_units, N_JOINTS, n_experts=s.n_experts),
            competence=jnp.zeros((s.n_experts,), jnp.float32), goal_q=goal_q, expert_q=expert_q, tp=tp,
            history=signals.history_init(s.n_goals, s.pei_window), trial=trial,
            trials_done=jnp.zeros((), jnp.int32), block=self.block_init(), memory=memory)

    def block_init(self) -> Block:
        zi = jnp.zeros((self.tps,), jnp.int32)
        return Block(zi, zi, zi, zi, jnp.zeros((self.tps,), jnp.float32), jnp.zeros((), jnp.int32),
                     self.goals.trial_record(self.tps))

    def train_step(self, st: GoalExpertState, params: GoalExpertParams) -> GoalExpertState:
        """One control step with learning and auto-reset (models.md §1.2-1.5, §4.2-4.3, §5.4)."""
        s = self.spec
        active = st.trials_done < self.tps
        key, k_noise, k_next = jax.random.split(jax.random.wrap_key_data(st.key), 3)
        tr = st.trial
        learns = tr.learns.astype(jnp.float32)  # levels 2-4 learn from this trial (Goals.learns)
        arm, feat, expert, o, o_noisy, noise, arms_next = self._act(k_noise, st.arms, tr, st.experts, st.competence,
                                                                    params)
        cands = self._start_candidates(k_next)
        touching = jax.vmap(lambda c: self.world.touching(c, params.spheres))
        if self.trial_end_skip:  # the step's fingertips; the next trial's candidates' in trial_end, if one ends
            touches = touching(arms_next.q[None])
        else:  # one kinematics call: this step's fingertips and the next trial's start candidates
            touches = touching(jnp.concatenate([arms_next.q[None], cands]))
        reached, ends, memory, record = self.goals.step(st.memory, touches[0], arm, tr.goal,
                                                        jax.random.fold_in(k_noise, 1), active)
        t = tr.t + 1
        timeout = (~ends) & (t >= s.max_steps)
        done = ends | timeout
        feat_next = rbf.activations(self.grid, self.arm_angles(arms_next.q, arm))
        delta = actor_critic.td_error(reached.astype(jnp.float32), actor_critic.value(expert, feat),
                                      actor_critic.value(expert, feat_next), ends, params.expert.gamma)
        experts = actor_critic.put(st.experts, tr.expert, actor_critic.update(
            expert, feat, o, o_noisy, delta, params.expert, active.astype(jnp.float32) * learns))
        b = st.block
        block = b._replace(active_steps=b.active_steps + active.astype(jnp.int32))
        end = done & active
        cont = Trial(tr.goal, tr.expert, t, noise, tr.p_start, tr.learns)

        def trial_end(c):
            """The updates of a trial that ends here (masked by `end` and `done`), the next trial's draw."""
            history, tp, goal_q, expert_q, competence, block, memory, trial, arms = c
            # TP-PEI (or TP-PE) for the goal selector, success for the expert selector and d_e
            end_f = end.astype(jnp.float32) * learns
            outcome = reached.astype(jnp.float32)
            history = signals.history_push(history, tr.goal, jnp.abs(outcome - tr.p_start), end & tr.learns)
            v = self.variant(params)
            pei_mode = 0 if params.pei_mode is None else params.pei_mode  # §1.4 [D]: "abs" unless the config says
            signal = jnp.where(v.pe_signal, signals.competence_pe(reached, tr.p_start),
                               signals.pei(history, tr.goal, pei_mode))
            tp = predictors.tp_update(tp, tr.goal, outcome, params.predictor_lr, end_f)
            goal_q = selector.update(goal_q, tr.goal, signal, params.alpha_goal, end_f)
            row = selector.update(indexing.take(expert_q, tr.goal), tr.expert, outcome, params.alpha_expert,
                                  end_f * v.decoupled.astype(jnp.float32))
            expert_q = indexing.set_at(expert_q, tr.goal, row)
            competence = indexing.add_at(competence, tr.expert, end_f * params.competence_smoothing
                                         * (outcome - indexing.take(competence, tr.expert)))
            slot = (jnp.arange(self.tps) == st.trials_done) & end
            put = lambda value, old: jnp.where(slot, value, old)  # noqa: E731
            block = block._replace(goal=put(tr.goal, block.goal), expert=put(tr.expert, block.expert),
                                   success=put(reached.astype(jnp.int32), block.success), steps=put(t, block.steps),
                                   signal=put(signal, block.signal),
                                   record={k: put(value, block.record[k]) for k, value in record.items()})
            memory = self.goals.next_trial(memory, end)  # unchanged where idle: Goals.step, end = done & active
            cand_touches = touching(cands) if self.trial_end_skip else touches[1:]
            fresh_arms, fresh = self._new_trial(k_next, arms, goal_q, expert_q, tp, params, (cands, cand_touches),
                                                memory)
            trial = jax.tree.map(lambda a, c: jnp.where(done, a, c), fresh, trial)
            arms = jax.tree.map(lambda a, c: jnp.where(done, a, c), fresh_arms, arms)
            return history, tp, goal_q, expert_q, competence, block, memory, trial, arms

        carry = (st.history, st.tp, st.goal_q, st.expert_q, st.competence, block, memory, cont, arms_next)
        if self.trial_end_skip:
            carry = replications.if_any_replication(end, trial_end, carry)
        else:
            carry = trial_end(carry)
        history, tp, goal_q, expert_q, competence, block, memory, trial, arms = carry
        # an idle replication stays as it was
        keep = lambda new, old: jax.tree.map(lambda a, c: jnp.where(active, a, c), new, old)  # noqa: E731
        return st._replace(key=jnp.where(active, jax.random.key_data(key), st.key), arms=keep(arms, st.arms),
                           experts=experts, competence=competence, goal_q=goal_q, expert_q=expert_q, tp=tp,
                           history=history, trial=keep(trial, tr), trials_done=st.trials_done + end.astype(jnp.int32),
                           block=block, memory=memory)

    # -- test --------------------------------------------------------------------------------
    def test_success(self, st: GoalExpertState, key, params: GoalExpertParams, trials_per_goal: int) -> jnp.ndarray:
        """Success rate per sphere [n_spheres]: trials_per_goal trials aimed at each sphere in parallel,
        learning off. The goal selected is the sphere's own (DS, CS) or the one Goals.test_goals names
        (GRAIL, §5.5; a sphere without one scores 0); the expert is drawn by that goal's expert selector
        (DS) [D], noise as in training [D]."""
        s = self.spec
        n_spheres = self.world.params.n_spheres
        plan = self.goals.test_goals(st.memory)
        unit, valid = plan if plan is not None else (jnp.arange(n_spheres, dtype=jnp.int32), jnp.ones(n_spheres, bool))
        spheres = jnp.repeat(jnp.arange(n_spheres, dtype=jnp.int32), trials_per_goal)
        keys = jax.random.split(key, spheres.shape[0])

        def start(k, sphere):
            k_expert, k_start, k_run = jax.random.split(k, 3)
            goal = indexing.take(unit, sphere)
            expert = self._draw_expert(jax.random.uniform(k_expert), st.expert_q, goal, params,
                                       self.goals.learns(st.memory, goal))
            arms = self.world.random_arm_start(k_start, st.arms, indexing.take(self.variant(params).expert_arms, expert),
                                               self.spec.start_candidates, params.spheres)
            trial = Trial(goal, expert, jnp.zeros((), jnp.int32), jnp.zeros((N_JOINTS,), jnp.float32),
                          jnp.zeros(()), jnp.array(False))
            return (arms, trial, sphere, jnp.array(False), jnp.array(False), jax.random.key_data(k_run))

        carry = jax.vmap(start)(keys, spheres)

        def step_one(c):
            arms, trial, sphere, success, over, kd = c
            k, k_noise = jax.random.split(jax.random.wrap_key_data(kd))
            arm, _, _, _, _, noise, arms_next = self._act(k_noise, arms, trial, st.experts, st.competence, params)
            going = (~over) & (trial.t < s.max_steps)
            hit, ends = self.goals.test_step(st.memory, self.world.touching(arms_next.q, params.spheres), arm, sphere)
            arms = jax.tree.map(lambda a, b: jnp.where(going, a, b), arms_next, arms)
            trial = trial._replace(t=trial.t + going.astype(jnp.int32), noise=jnp.where(going, noise, trial.noise))
            return arms, trial, sphere, success | (going & hit), over | (going & ends), jax.random.key_data(k)

        def cond(c):
            _, trial, _, _, over, _ = c
            return jnp.any((~over) & (trial.t < s.max_steps))

        success = jax.lax.while_loop(cond, jax.vmap(step_one), carry)[3]
        rate = jnp.mean(success.reshape(n_spheres, trials_per_goal).astype(jnp.float32), axis=1)
        return jnp.where(valid, rate, 0.0)

"""The chapter-3 controller's pieces (models.md §2.2-2.3): the input codings of the eye and arm
sub-controllers, the fovea and touch event predictors trained by TD, and the reinforcement of each
condition, as pure functions; then ``DopamineSystem``, the trial loop that joins them to envs/eye_arm.py
(one replication; the engine vmaps it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import actor_critic, rbf
from imjax.envs import arm2d, eye_arm

TOUCH_FLAG_MODES = ("copies", "rbf")  # [D] §2.2: the flag selects a grid copy, or is one more RBF dimension
OFF_RETINA_MODES = ("zero", "clip")  # [D] §2.1: the arm's input when the hand is off the retina
# [D] §2.2, §2.5: the grasp unit's o^n − o in its actor update: the binary action minus the output; the noisy
# sigmoid minus the output (eq. 3.4 as for the other units); binary(o + noise) − binary(o)
GRASP_ERRORS = ("binary", "noise", "change")
PREDICTOR_BIAS_MODES = ("none", "learned")  # §2.3: eq. 3.12 has no bias; the variant learns one with input 1
TOUCH_FLAG, OFF_RETINA, GRASP_ERROR = TOUCH_FLAG_MODES[0], OFF_RETINA_MODES[0], GRASP_ERRORS[0]  # the defaults
PREDICTOR_BIAS = PREDICTOR_BIAS_MODES[0]
# §2.3, §2.5: the event predictors' planned displacement: the executed (noisy, clipped) command, or the command
# before its noise (the study's "programmed displacement"; the same clipping: the table, the joint limits)
PREDICTOR_DISPLACEMENTS = ("executed", "before_noise")
PREDICTOR_DISPLACEMENT = PREDICTOR_DISPLACEMENTS[0]
CONDITIONS = ("intrinsic", "extrinsic", "subtasks")
INTRINSIC, EXTRINSIC, SUBTASKS = range(len(CONDITIONS))  # a condition's index: traced, one program for all

OFFSET_GRID = rbf.RBFGrid((-7.0, -7.0), (7.0, 7.0), (7, 7))  # an object's offset from the fovea (§2.2)
ANGLE_GRID = rbf.RBFGrid((arm2d.JOINT_LO,) * 2, (arm2d.JOINT_HI,) * 2, (7, 7))  # (α, β)
FLAG_GRID = rbf.RBFGrid((0.0,), (1.0,), (2,))  # the touch flag as an RBF dimension, centres {0, 1}
# one grid per axis of the event predictors (§2.3): (offset, planned displacement)
EVENT_GRID = rbf.RBFGrid((-7.0, -25.0), (7.0, 25.0), (35, 35))
EVENT_FEATURES = 2 * EVENT_GRID.n_units


class Codings(NamedTuple):
    """The [D] input and update codings of §2.2 as traced booleans, so that a sensitivity sweep's variants
    share one program."""

    flag_rbf: jnp.ndarray  # the touch flag is one more RBF dimension (else it selects a grid copy)
    off_retina_clip: jnp.ndarray  # hand off the retina: its offset clipped to the retina (else the arm's input is 0)
    grasp_noise: jnp.ndarray  # the grasp unit's o^n is its noisy sigmoid (else the binary action)
    grasp_change: jnp.ndarray  # its o^n − o is binary(o + noise) − binary(o) (GRASP_ERRORS' "change")
    predictor_bias: jnp.ndarray  # the event predictors' bias learns with input 1 (§2.3's variant; else none)
    displacement_before_noise: jnp.ndarray  # the predictors' planned displacement is the noise-free command


def codings(touch_flag: str = TOUCH_FLAG, off_retina: str = OFF_RETINA, grasp_error: str = GRASP_ERROR,
            predictor_bias: str = PREDICTOR_BIAS, predictor_displacement: str = PREDICTOR_DISPLACEMENT) -> Codings:
    for name, value, choices in (("touch_flag", touch_flag, TOUCH_FLAG_MODES), ("off_retina", off_retina, OFF_RETINA_MODES),
                                 ("grasp_error", grasp_error, GRASP_ERRORS),
                                 ("predictor_bias", predictor_bias, PREDICTOR_BIAS_MODES),
                                 ("predictor_displacement", predictor_displacement, PREDICTOR_DISPLACEMENTS)):
        if value not in choices:
            raise ValueError(f"{name}: one of {choices}, got {value!r}")
    return Codings(jnp.asarray(touch_flag == "rbf"), jnp.asarray(off_retina == "clip"), jnp.asarray(grasp_error == "noise"),
                   jnp.asarray(grasp_error == "change"), jnp.asarray(predictor_bias == "learned"),
                   jnp.asarray(predictor_displacement == "before_noise"))


def flag_weights(flag: jnp.ndarray, flag_rbf) -> jnp.ndarray:
    """[2] weights of a grid's two copies: (1 − f, f) (only the selected copy is active) or, with
    flag_rbf, the RBF activations of f over the centres {0, 1}."""
    f = jnp.asarray(flag, jnp.float32)
    return jnp.where(flag_rbf, rbf.activations(FLAG_GRID, f[None]), jnp.stack([1.0 - f, f]))


def with_flag(features: jnp.ndarray, flag, flag_rbf) -> jnp.ndarray:
    """The grid × binary flag coding (models.md §1.1): the features twice, weighted by flag_weights."""
    w = flag_weights(flag, flag_rbf)
    return jnp.concatenate([w[0] * features, w[1] * features])


def seen_features(offset: jnp.ndarray, seen: jnp.ndarray) -> jnp.ndarray:
    """An object's offset on the 7 × 7 retina grid; zeros when it is not on the retina (§2.2)."""
    return rbf.activations(OFFSET_GRID, offset) * seen.astype(jnp.float32)


def eye_features(sens, flag_rbf, distractor: bool) -> jnp.ndarray:
    """The eye's input (§2.2): the food's offset grid × touch flag (98 units); set-up 2 adds the
    distractor's (196)."""
    parts = [with_flag(seen_features(sens.food_offset, sens.food_seen), sens.touch, flag_rbf)]
    if distractor:
        parts.append(with_flag(seen_features(sens.distractor_offset, sens.distractor_seen), sens.touch, flag_rbf))
    return jnp.concatenate(parts)


def arm_features(q: jnp.ndarray, sens, flag_rbf, off_retina_clip) -> jnp.ndarray:
    """The arm's input (§2.2): (α, β) on 7 × 7 × the hand's offset from the fovea on 7 × 7 × touch flag
    (4,802 units). Hand off the retina: every unit 0, or with off_retina_clip the offset clipped to the
    retina (the grid clips its inputs)."""
    joint = (rbf.activations(ANGLE_GRID, q)[:, None] * rbf.activations(OFFSET_GRID, sens.hand_offset)[None, :]).reshape(-1)
    joint = joint * (sens.hand_seen | off_retina_clip).astype(jnp.float32)
    return with_flag(joint, sens.touch, flag_rbf)


def event_features(offset: jnp.ndarray, planned: jnp.ndarray) -> jnp.ndarray:
    """An event predictor's input (§2.3): (offset x, planned Δx) and (offset y, planned Δy) on two 35 × 35
    grids (2,450 units)."""
    return jnp.concatenate([rbf.activations(EVENT_GRID, jnp.stack([offset[0], planned[0]])),
                            rbf.activations(EVENT_GRID, jnp.stack([offset[1], planned[1]]))])


def event_prediction(w: jnp.ndarray, b: jnp.ndarray, feat: jnp.ndarray) -> jnp.ndarray:
    """P = σ(b + w · a): the predicted activation of a sensor after the step (weights 0: P = 0.5 [D])."""
    return jax.nn.sigmoid(b + jnp.dot(w, feat))


def event_td_update(w, b, feat_prev, achieved, p_next, p_prev, terminal, gamma, lr, learn_bias=False):
    """δ_p = A_t + γ_p P_t − P_{t−1} (P_t = 0 when a world event ended the trial), Δw = η_p δ_p a_{t−1}
    (eq. 3.12: the weights only; the bias stays at 0, or learns with input 1 in the variant learn_bias,
    §2.3); returns (w, b, δ_p)."""
    delta = jnp.asarray(achieved, jnp.float32) + gamma * jnp.where(terminal, 0.0, p_next) - p_prev
    return w + lr * delta * feat_prev, jnp.where(learn_bias, b + lr * delta, b), delta


def intrinsic(achieved, prediction) -> jnp.ndarray:
    """R = max(0, A − P): the sensor's activation after the step less its prediction made before (§2.3)."""
    return jnp.maximum(0.0, jnp.asarray(achieved, jnp.float32) - prediction)


def event_reinforcements(condition, events, predictions) -> jnp.ndarray:
    """[n] the event reinforcements a condition receives (§2.4; condition: its index in CONDITIONS, may be
    traced): intrinsic max(0, A − P); sub-tasks the same with P ≡ 0; extrinsic none."""
    c = jnp.asarray(condition)
    received = intrinsic(events, jnp.where(c == SUBTASKS, 0.0, predictions))
    return jnp.where(c == EXTRINSIC, 0.0, received)


def reinforcement(condition, eaten, reward_eat, events, predictions, grasp, grasp_cost) -> jnp.ndarray:
    """R of one transition (§2.3-2.4). events [n] sensor activations after the step (fovea on food, [fovea
    on the distractor,] touch), predictions [n] made before it. Re + the event reinforcements of the
    condition (event_reinforcements) − the grasp cost."""
    base = reward_eat * jnp.asarray(eaten, jnp.float32) - grasp_cost * jnp.asarray(grasp, jnp.float32)
    return base + jnp.sum(event_reinforcements(condition, events, predictions))



# -- the trial loop (models.md §2.1-2.4) ------------------------------------------------------------

REWARD_EVENTS = ("Rf", "Rf_distractor", "Rt")  # segment_metrics' reward_events_per_step
# §2.4: a test's counts, of trials (eaten, with a look, a touch, a hold) and of steps (food or distractor in
# the fovea, touching, grasp on; all steps); test_fractions turns them into the study's percentages
TRIAL_COUNTS = ("eaten", "look_trials", "touch_trials", "hold_trials")
STEP_COUNTS = ("look_steps", "look_distractor_steps", "touch_steps", "grasp_steps")
TEST_COUNTS = TRIAL_COUNTS + STEP_COUNTS + ("steps",)
TEST_MEASURES = TRIAL_COUNTS + STEP_COUNTS


def test_fractions(counts, trials: int) -> dict:
    """TEST_MEASURES as fractions of the test's trials or steps, from counts [..., TEST_COUNTS]."""
    c = np.asarray(counts).astype(np.float32)
    steps = np.maximum(c[..., TEST_COUNTS.index("steps")], 1.0)
    out = {m: c[..., TEST_COUNTS.index(m)] / np.float32(trials) for m in TRIAL_COUNTS}
    return out | {m: c[..., TEST_COUNTS.index(m)] / steps for m in STEP_COUNTS}


@dataclass(frozen=True)
class DopamineSpec:
    """Static choices (they shape the program): the world's fixed sizes (set-up 2 adds the distractor's
    inputs and predictor)."""

    world: eye_arm.EyeArmParams = eye_arm.EyeArmParams()
    eye_range: float = 8.0  # [-8, 8] per step (§2.2)
    joint_range: float = 25.0  # [-25°, 25°] per step (§2.2)

    @property
    def n_events(self) -> int:
        """Event predictors: fovea on food, [fovea on the distractor,] touch."""
        return 3 if self.world.distractor else 2


class DopamineParams(NamedTuple):
    """Traced numbers (§2.2-2.4): the conditions, the Re sweep and the §2.5 variants are axes of these."""

    condition: jnp.ndarray  # int32 index in CONDITIONS
    expert: actor_critic.ExpertParams  # γ = 0.9, η_c = 0.02, η_a = 0.2
    eye_noise: jnp.ndarray  # 0.02
    arm_noise: jnp.ndarray  # 0.2
    predictor_gamma: jnp.ndarray  # γ_p = 0.7
    predictor_lr: jnp.ndarray  # η_p = 0.00008
    reward_eat: jnp.ndarray  # Re
    grasp_cost: jnp.ndarray  # 0.0001
    geometry: eye_arm.Geometry  # the world's [D] sizes (§2.1, §2.5)
    codings: Codings  # the [D] codings (§2.2, §2.5)


class Pending(NamedTuple):
    """The event predictors' update for the previous step, applied once this step's prediction is made.
    a_{t-1} is carried as its inputs (4 numbers per predictor) and recomputed: the same numbers as carrying
    its 2,450 features, for a fifth less state to read and write each step."""

    offset: jnp.ndarray  # [n_events, 2] the offsets of a_{t-1}'s inputs (event_arguments)
    planned: jnp.ndarray  # [n_events, 2] the planned displacements
    prediction: jnp.ndarray  # [n_events] P_{t-1}
    valid: jnp.ndarray  # [] bool: a step of this trial is pending


class Block(NamedTuple):
    """One segment's training record (§2.4): trials eaten, steps, and the sums over its steps of Rf, Rt,
    R other."""

    eaten: jnp.ndarray  # [] int32 trials eaten
    reward_events: jnp.ndarray  # [n_events] sums over the segment's steps of max(0, A − P)
    active_steps: jnp.ndarray  # [] int32


class DopamineState(NamedTuple):
    key: jnp.ndarray
    test_key: jnp.ndarray
    world: eye_arm.EyeArmState
    eye: actor_critic.ExpertState
    arm: actor_critic.ExpertState
    pred_w: jnp.ndarray  # [n_events, EVENT_FEATURES]
    pred_b: jnp.ndarray  # [n_events]
    pending: Pending
    trials_done: jnp.ndarray
    block: Block


class Action(NamedTuple):
    o_eye: jnp.ndarray  # [2] actor outputs
    o_eye_noisy: jnp.ndarray
    o_arm: jnp.ndarray  # [3] (Δα, Δβ, grasp)
    o_arm_noisy: jnp.ndarray  # the o^n of the arm's actor update (grasp: binary or noisy, §2.2 [D])
    eye_delta: jnp.ndarray  # [2] units
    joint_delta: jnp.ndarray  # [2] degrees
    grasp: jnp.ndarray  # [] bool
    eye_command: jnp.ndarray  # [2] the eye's command before its noise (units)
    joint_command: jnp.ndarray  # [2] the arm's joint command before its noise (degrees)


class DopamineSystem:
    """The chapter-3 controller on the eye-arm world, one replication (vmap for a batch): the engine's
    GroupSystem (engine/segment.py)."""

    def __init__(self, spec: DopamineSpec, trials_per_segment: int):
        self.spec = spec
        self.tps = trials_per_segment
        self.n_eye = 2 * OFFSET_GRID.n_units * (2 if spec.world.distractor else 1)
        self.n_arm = 2 * ANGLE_GRID.n_units * OFFSET_GRID.n_units

    # -- pieces ------------------------------------------------------------------------------
    def features(self, world: eye_arm.EyeArmState, params: DopamineParams):
        c = params.codings
        sens = eye_arm.sensors(world, self.spec.world, params.geometry)
        return (sens, eye_features(sens, c.flag_rbf, self.spec.world.distractor),
                arm_features(world.q, sens, c.flag_rbf, c.off_retina_clip))

    def act(self, key, eye, arm, x_eye, x_arm, params: DopamineParams) -> Action:
        """Both actors' outputs, noise U[−0.02, 0.02] (eye) and U[−0.2, 0.2] (arm), the remapped commands
        and the grasp (its noisy output over 0.5) (§2.2)."""
        k_eye, k_arm = jax.random.split(key)
        o_e = actor_critic.actor_output(eye, x_eye)
        o_e_noisy = actor_critic.noisy_command(o_e, jax.random.uniform(k_eye, (2,), minval=-1.0, maxval=1.0)
                                               * params.eye_noise)
        o_a = actor_critic.actor_output(arm, x_arm)
        noise = jax.random.uniform(k_arm, (3,), minval=-1.0, maxval=1.0) * params.arm_noise
        grasp = o_a[2] + noise[2] > 0.5
        o_a_noisy = actor_critic.noisy_command(o_a, noise)
        binary = grasp.astype(jnp.float32)
        change = o_a[2] + (binary - (o_a[2] > 0.5).astype(jnp.float32))  # o^n − o = binary(o + noise) − binary(o)
        o_a_noisy = o_a_noisy.at[2].set(jnp.where(params.codings.grasp_noise, o_a_noisy[2],
                                                  jnp.where(params.codings.grasp_change, change, binary)))
        eye_command = lambda o: (2.0 * o - 1.0) * self.spec.eye_range  # noqa: E731  [0, 1] -> [-8, 8]
        joint_command = lambda o: (2.0 * o - 1.0) * self.spec.joint_range  # noqa: E731  -> [-25°, 25°]
        return Action(o_e, o_e_noisy, o_a, o_a_noisy, eye_command(o_e_noisy), joint_command(o_a_noisy[:2]), grasp,
                      eye_command(o_e), joint_command(o_a[:2]))

    def planned_moves(self, world: eye_arm.EyeArmState, act: Action, moved: eye_arm.Moved,
                      params: DopamineParams) -> eye_arm.Moved:
        """The predictors' planned displacements (§2.3): the step's executed moves, or (the before-noise variant,
        §2.5) the moves of the command before its noise from the same world, under the same clipping."""
        commanded = eye_arm.moves(world, act.eye_command, act.joint_command, self.spec.world)
        return jax.tree.map(lambda c, m: jnp.where(params.codings.displacement_before_noise, c, m), commanded, moved)

    def event_arguments(self, sens, eye_move, hand_move) -> tuple[jnp.ndarray, jnp.ndarray]:
        """The predictors' inputs ([n_events, 2] offsets, [n_events, 2] planned displacements): fovea on food
        (food offset, eye move), [fovea on the distractor (its offset, eye move),] touch (hand − food, hand
        move)."""
        offsets = [sens.food_offset] + ([sens.distractor_offset] if self.spec.world.distractor else []) \
            + [sens.hand_minus_food]
        planned = [eye_move] * (len(offsets) - 1) + [hand_move]
        return jnp.stack(offsets), jnp.stack(planned)

    def event_inputs(self, offsets, planned) -> jnp.ndarray:
        """[n_events, EVENT_FEATURES]: each predictor's features of its inputs (event_arguments)."""
        return jax.vmap(event_features)(offsets, planned)

    def events(self, sens) -> jnp.ndarray:
        """[n_events] the sensors' binary activations."""
        rows = [sens.fovea_food] + ([sens.fovea_distractor] if self.spec.world.distractor else []) + [sens.touch]
        return jnp.stack(rows).astype(jnp.float32)

    def _predictions(self, w, b, feat):
        return jax.vmap(event_prediction)(w, b, feat)

    def _predictor_update(self, w, b, feat_prev, achieved, p_next, p_prev, terminal, params, gate):
        w2, b2, _ = jax.vmap(event_td_update, in_axes=(0, 0, 0, 0, 0, 0, None, None, None, None))(
            w, b, feat_prev, achieved, p_next, p_prev, terminal, params.predictor_gamma, params.predictor_lr,
            params.codings.predictor_bias)
        return jnp.where(gate, w2, w), jnp.where(gate, b2, b)

    # -- replication -------------------------------------------------------------------------
    def init(self, key, params: DopamineParams) -> DopamineState:
        k_run, k_test, k_world = jax.random.split(key, 3)
        n = self.spec.n_events
        return DopamineState(jax.random.key_data(k_run), jax.random.key_data(k_test),
                             eye_arm.reset(k_world, self.spec.world, params.geometry), actor_critic.init(self.n_eye, 2),
                             actor_critic.init(self.n_arm, 3), jnp.zeros((n, EVENT_FEATURES), jnp.float32),
                             jnp.zeros((n,), jnp.float32),
                             Pending(jnp.zeros((n, 2), jnp.float32), jnp.zeros((n, 2), jnp.float32),
                                     jnp.zeros((n,), jnp.float32), jnp.asarray(False)),
                             jnp.zeros((), jnp.int32), self.block_init())

    def block_init(self) -> Block:
        zi = jnp.zeros((), jnp.int32)
        return Block(zi, jnp.zeros((self.spec.n_events,), jnp.float32), zi)

    def train_step(self, st: DopamineState, params: DopamineParams, trials_per_segment: int | None = None):
        """One step with learning and auto-reset (§2.1-2.3); unchanged once the segment's trials are done
        (the segment's length is the system's own; trials_per_segment is the engine's GroupSystem argument)."""
        s = self.spec
        active = st.trials_done < self.tps
        learn_events = active & (params.condition == INTRINSIC)  # the other conditions use no prediction
        key, k_act, k_eval, k_reset = jax.random.split(jax.random.wrap_key_data(st.key), 4)
        sens, x_eye, x_arm = self.features(st.world, params)
        act = self.act(k_act, st.eye, st.arm, x_eye, x_arm, params)
        world, moved = eye_arm.step(st.world, act.eye_delta, act.joint_delta, act.grasp, s.world, params.geometry)
        # P_t from the pre-step sensors and the displacements the step executed (§2.3): a prediction made
        # before the step, as it reads nothing of the step's outcome
        planned = self.planned_moves(st.world, act, moved, params)
        args_p = self.event_arguments(sens, planned.eye, planned.hand)
        feat_p = self.event_inputs(*args_p)
        p_now = self._predictions(st.pred_w, st.pred_b, feat_p)
        # the previous step's predictor update: δ = A_t + γ_p P_t − P_{t-1}, with a_{t-1}
        feat_prev = self.event_inputs(st.pending.offset, st.pending.planned)
        w, b = self._predictor_update(st.pred_w, st.pred_b, feat_prev, self.events(sens), p_now,
                                      st.pending.prediction, False, params, learn_events & st.pending.valid)
        sens2, x_eye2, x_arm2 = self.features(world, params)
        achieved = self.events(sens2)  # A_{t+1}
        reward = reinforcement(params.condition, world.eaten, params.reward_eat, achieved, p_now, act.grasp,
                               params.grasp_cost)
        earned = event_reinforcements(params.condition, achieved, p_now)  # for the record (XLA computes it once)
        event_end = world.done
        done = event_end | eye_arm.timed_out(world, s.world)
        gate = active.astype(jnp.float32)
        experts = []
        for expert, x, x2, o, o_noisy in ((st.eye, x_eye, x_eye2, act.o_eye, act.o_eye_noisy),
                                          (st.arm, x_arm, x_arm2, act.o_arm, act.o_arm_noisy)):
            delta = actor_critic.td_error(reward, actor_critic.value(expert, x), actor_critic.value(expert, x2),
                                          event_end, params.expert.gamma)
            experts.append(actor_critic.update(expert, x, o, o_noisy, delta, params.expert, gate))
        eye, arm = experts
        # this step's predictor update where the trial ends: P_{t+1} = 0 at a world event; at the time-out
        # the prediction of one extra evaluation-only step (§2.3)
        extra = self.act(k_eval, eye, arm, x_eye2, x_arm2, params)
        _, extra_moved = eye_arm.step(world, extra.eye_delta, extra.joint_delta, extra.grasp, s.world,  # not taken
                                      params.geometry)
        extra_moved = self.planned_moves(world, extra, extra_moved, params)
        p_extra = self._predictions(w, b, self.event_inputs(*self.event_arguments(sens2, extra_moved.eye,
                                                                                  extra_moved.hand)))
        w, b = self._predictor_update(w, b, feat_p, achieved, p_extra, p_now, event_end, params, learn_events & done)
        pending = Pending(*args_p, p_now, ~done)
        blk = st.block
        block = Block(blk.eaten + (world.eaten & active).astype(jnp.int32),
                      blk.reward_events + gate * earned,
                      blk.active_steps + active.astype(jnp.int32))
        world = jax.tree.map(lambda a, c: jnp.where(done, a, c), eye_arm.reset(k_reset, s.world, params.geometry), world)
        keep = lambda new, old: jax.tree.map(lambda a, c: jnp.where(active, a, c), new, old)  # noqa: E731
        return st._replace(key=jnp.where(active, jax.random.key_data(key), st.key), world=keep(world, st.world),
                           eye=eye, arm=arm, pred_w=keep(w, st.pred_w), pred_b=keep(b, st.pred_b),
                           pending=keep(pending, st.pending), trials_done=st.trials_done + (done & active),
                           block=block)

    def segment_metrics(self, st: DopamineState) -> dict:
        """Trials eaten and steps of the segment; the mean per step of the event reinforcements as
        REWARD_EVENTS (Rf food, Rf distractor: 0 in set-up 1, Rt), so that both set-ups' rows share one array."""
        b = st.block
        per_step = b.reward_events / jnp.maximum(b.active_steps, 1)
        if not self.spec.world.distractor:
            per_step = jnp.stack([per_step[0], jnp.zeros(()), per_step[1]])
        return {"eaten_trials": b.eaten, "steps": b.active_steps, "reward_events_per_step": per_step}

    # -- test --------------------------------------------------------------------------------
    def test(self, st: DopamineState, key, params: DopamineParams, trials: int) -> jnp.ndarray:
        """TEST_COUNTS over `trials` trials in parallel, learning off, noise on [D] (§2.4): int32 counts, so
        that a run's record is exact and small (test_fractions gives the study's percentages)."""
        s = self.spec

        def start(k):
            k_world, k_run = jax.random.split(k)
            zero = jnp.zeros((), jnp.int32)
            return eye_arm.reset(k_world, s.world, params.geometry), jax.random.key_data(k_run), (zero,) * 6

        def step_one(c):
            world, kd, (look, look_d, touch, hold, grasp, steps) = c
            going = ~world.done & ~eye_arm.timed_out(world, s.world)
            k, k_act = jax.random.split(jax.random.wrap_key_data(kd))
            sens, x_eye, x_arm = self.features(world, params)
            act = self.act(k_act, st.eye, st.arm, x_eye, x_arm, params)
            new, _ = eye_arm.step(world, act.eye_delta, act.joint_delta, act.grasp, s.world, params.geometry)
            sens2 = eye_arm.sensors(new, s.world, params.geometry)
            g = going.astype(jnp.int32)
            counts = (look + g * sens2.fovea_food, look_d + g * sens2.fovea_distractor, touch + g * sens2.touch,
                      hold + g * new.held, grasp + g * act.grasp, steps + g)
            world = jax.tree.map(lambda a, b: jnp.where(going, a, b), new, world)
            return world, jax.random.key_data(k), counts

        def cond(c):
            world = c[0]
            return jnp.any(~world.done & ~eye_arm.timed_out(world, s.world))

        world, _, (look, look_d, touch, hold, grasp, steps) = jax.lax.while_loop(
            cond, jax.vmap(step_one), jax.vmap(start)(jax.random.split(key, trials)))
        count = lambda x: jnp.sum(x.astype(jnp.int32))  # noqa: E731
        return jnp.stack([count(world.eaten), count(look > 0), count(touch > 0), count(hold > 0), count(look),
                          count(look_d), count(touch), count(grasp), count(steps)])

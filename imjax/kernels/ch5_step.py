"""The iCub goal-expert training step of chapters 5 and 6 (DS and CS with TouchGoals; GRAIL, DS and CS with
systems/grail.EventGoals) as one Pallas kernel a control step around MJX's kinematics (models.md §1.2-1.5,
§4.1-4.3, §5.1-5.4; issue 43; docs/fused_segment_kernel.md, "Chapters 5 and 6").

The reference is `GoalExpertSystem.train_step`. A loop iteration here is
  1. MJX: the fingertips of the step's new configuration and of the next trial's 4 start candidates
     (one batched kinematics call, as the reference makes it), and the touches;
  2. XLA: the step's random numbers, drawn from the replication's key exactly as the reference draws them;
  3. the kernel, one program per replication: the step's learning (touch, TD error, the expert's update in
     place of its rows), a trial's end (TP-PEI history, TP, the selectors, d_e, the block's record, the next
     trial's draw and start), then the next step's action (the expert's RBF features, actor output, §1.5's
     noise and the kinematic world's velocity step), which the next iteration's kinematics call judges.
With EventGoals (chapter 6) the learning also lights the touched spheres as their schedules say and, in a step
whose event map is not blank (about once a trial), matches the event against the selected goal and lets level 1
learn from it (core/goal_formation.learn: IR-V's winner and ER-M's Hebbian weights), in passes over the 4,800
pixels in chunks of PIXEL_CHUNK under a branch that the other programs skip.
So a step is one kernel launch beside MJX's, where the XLA step is ~60 (docs/performance.md). With world.kinematics =
"closed_form" the kernel computes the touches itself (the closed form of robots/icub_fk, in lane form), so a step
is the kernel and the random numbers alone. The arrays
are the reference's padded to powers of two (RBF units to 1,024 lanes, the PEI ring to 128, the block to
512): pads hold 0 and are masked out of every sum and draw, so the results equal the reference's up to float
rounding (the order of the sums), which can tip a discrete event (a touch, a draw) on a later step.

The pieces in lane form (the closed-form touches, level 1's passes, the random numbers) are kernels/icub_lanes.py.
`train_segment(system, states, params, interpret)` converts a group's batched GoalExpertState to the
kernel's arrays, runs the segment's loop and converts back. Only what the kernel implements is accepted
(`unsupported` names the rest): TouchGoals and EventGoals, the kinematic world.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.core import actor_critic, goal_formation, indexing, predictors, selector, signals
from imjax.envs import icub_reach
from imjax.kernels import icub_lanes, lanes, threefry
from imjax.systems import grail
from imjax.systems import icub_goal_expert as ge

N_JOINTS = ge.N_JOINTS  # per arm; q and v hold both arms' 2 × 4
# which step chapter 5's runs use (speed only, like icub_goal_expert.TRIAL_END_SKIP: not a config field, so that a
# run's config and checkpoints do not depend on it): "xla" (GoalExpertSystem.train_step in the XLA loop), "pallas"
# (this kernel) or "auto" (pallas on a GPU where the systems are supported, else xla: on an H100 the kernel's step
# was 0.68x the XLA step at batch 60 and 0.88x at 2,048, the same arrays bit for bit; docs/performance.md); the
# environment variable overrides it
STEP_KERNEL = "auto"
STEP_KERNEL_ENV = "IMJAX_CH5_STEP_KERNEL"
# where the kernel's step gets its random numbers (speed only, the same stream): "kernel" (drawn inside it from the
# replication's key by kernels/threefry, jax.random's threefry in uint32 arithmetic: a step is then MJX's
# kinematics call and the kernel) or "xla" (step_randoms, drawn by XLA between the kernels). On an H200 (3924fa7)
# "kernel" gave the XLA step's arrays bit for bit and its step was 0.83-0.93x the "xla" option's at batch 60 (DS, GRAIL,
# exp. 1's group, chapter 5's DS; docs/performance.md)
RANDOMS = "kernel"
# the goals "auto" runs in the kernel on a GPU: those whose kernel runs were checked on a GPU against the XLA step
# (chapter 5's TouchGoals on an H100, chapter 6's EventGoals on an H200; docs/performance.md)
AUTO_GOALS = (ge.TouchGoals, grail.EventGoals)
NUM_WARPS = 4  # warps a program (one replication); IMJAX_CH5_KERNEL_WARPS sets it without editing the code (a bench)
WARPS_ENV = "IMJAX_CH5_KERNEL_WARPS"
if os.environ.get(WARPS_ENV):
    if os.environ[WARPS_ENV] not in ("1", "2", "4", "8", "16"):
        raise ValueError(f"{WARPS_ENV} = {os.environ[WARPS_ENV]!r}: one of 1, 2, 4, 8, 16")
    NUM_WARPS = int(os.environ[WARPS_ENV])
PIXEL_CHUNK = 512  # level 1's pixels a pass handles at a time (EventGoals): [goal rows, PIXEL_CHUNK] arrays
# trial_i's lanes (CLOCK: EventMemory.trials, the spheres' schedule clock)
GOAL, EXPERT, T, LEARNS, TRIALS_DONE, ACTIVE_STEPS, CLOCK = range(7)
# the floats of StepParams.floats
(GAMMA, LR_CRITIC, LR_ACTOR, TAU_GOAL, ALPHA_GOAL, TAU_EXPERT, ALPHA_EXPERT, PREDICTOR_LR, NOISE_SCALE,
 NOISE_SMOOTHING, COMPETENCE_SMOOTHING) = range(11)
# the ints of StepParams.ints (GIVEN: EventMemory.given, a DS or CS replication in GRAIL's group)
DECOUPLED, PE_SIGNAL, PEI_MODE, LEARN_BIAS, GIVEN = range(5)
# the rows of StepState.block_i (SPHERE, LIT, WINNER: EventGoals' record) and of block_f (ERM_FROM_IRV: EventGoals')
B_GOAL, B_EXPERT, B_SUCCESS, B_STEPS, B_SPHERE, B_LIT, B_WINNER = range(7)
B_SIGNAL, B_ERM_FROM_IRV = range(2)
# the rows of StepState.sphere_i (EventMemory.spheres) and of StepParams.schedule_i (the replication's schedule)
PRESENT, LIT_NOW, LIT_COUNT = range(3)
APPEARS_AT, ACTIVE_FROM, LIGHT_LIMIT = range(3)


def step_kernel_setting() -> str:
    """STEP_KERNEL, or the value of IMJAX_CH5_STEP_KERNEL where it is set (a ValueError naming a bad one)."""
    value = os.environ.get(STEP_KERNEL_ENV, STEP_KERNEL)
    if value not in ("auto", "xla", "pallas"):
        raise ValueError(f"{STEP_KERNEL_ENV} = {value!r}: one of 'auto', 'xla', 'pallas'")
    return value


class StepState(NamedTuple):
    """A group's state as the kernel keeps it ([B, ...], padded). The first fields are GoalExpertState's
    (trial_i: goal, expert, t, learns, trials_done, block's active_steps, the goals' clock; trial_f: p_start);
    then EventGoals' memory (level 1's weights in pixel chunks, the goals formed, the spheres' state; arrays of one
    entry with TouchGoals); the last five are the pending action of the next step (its new joint angles and
    velocities, o, o^n and noise n), which the next iteration's kinematics call and learning judge."""

    actor_w: jnp.ndarray  # [B, E, 4, F]
    actor_b: jnp.ndarray  # [B, E, 4]
    critic_w: jnp.ndarray  # [B, E, F]
    q: jnp.ndarray  # [B, 8]
    v: jnp.ndarray  # [B, 8]
    competence: jnp.ndarray  # [B, E]
    goal_q: jnp.ndarray  # [B, G]
    expert_q: jnp.ndarray  # [B, G, E]
    tp: jnp.ndarray  # [B, G]
    history: jnp.ndarray  # [B, G, H]
    history_count: jnp.ndarray  # [B, G] int32
    noise: jnp.ndarray  # [B, 4]
    trial_f: jnp.ndarray  # [B, 2]
    trial_i: jnp.ndarray  # [B, 8] int32
    block_i: jnp.ndarray  # [B, 4 or 8, NB] int32: each trial's goal, expert, success, steps (+ sphere, lit, winner)
    block_f: jnp.ndarray  # [B, 1 or 2, NB]: each trial's signal (+ erm_from_irv)
    irv_w: jnp.ndarray  # [B, NC, G, C] level 1's IR-V weights w_gj, pixel j = chunk · C + lane (EventGoals)
    irv_v: jnp.ndarray  # [B, NC, G, C] IR-V -> ER-M weights v_gj
    formed: jnp.ndarray  # [B, G] int32: goal g formed (max_j v_gj ≥ 0.25), kept beside v
    sphere_i: jnp.ndarray  # [B, 4, S] int32: rows present, lit this step, times lit (EventMemory.spheres)
    next_q: jnp.ndarray  # [B, 8]
    next_v: jnp.ndarray  # [B, 8]
    next_o: jnp.ndarray  # [B, 4]
    next_o_noisy: jnp.ndarray  # [B, 4]
    next_noise: jnp.ndarray  # [B, 4]
    # the replication's key and the random numbers the pending step's learning will use (RANDOMS = "kernel": drawn
    # by the kernel from that key with the pending action's normal; unused with "xla")
    key: jnp.ndarray  # [B, 2] uint32: the key data of the pending step (GoalExpertState.key after the steps done)
    pending_candidates: jnp.ndarray  # [B, C, 8]
    pending_uniforms: jnp.ndarray  # [B, 2]
    pending_light: jnp.ndarray  # [B, S]


class StepInputs(NamedTuple):
    """A step's inputs from XLA ([B, ...]; with RANDOMS = "kernel" only the touches, the rest unused)."""

    touches: jnp.ndarray  # [B, R, L] int32: row 0 the step's new configuration, rows 1..C the candidates; lane a·S + s
    candidates: jnp.ndarray  # [B, C, 8] the next trial's start candidates (world.start_candidates)
    uniforms: jnp.ndarray  # [B, 2]: the next trial's goal and expert draws
    normal: jnp.ndarray  # [B, 4]: N(0, 1) of the next step's noise (§1.5)
    light: jnp.ndarray  # [B, S]: the uniforms of the step's lighting draws (EventGoals.step; [B, 1] unused otherwise)


class StepParams(NamedTuple):
    """Per-replication numbers ([B, ...])."""

    floats: jnp.ndarray  # [B, 16] (GAMMA, …)
    ints: jnp.ndarray  # [B, 8] int32 (DECOUPLED, …)
    goal_mask: jnp.ndarray  # [B, G] int32
    expert_mask: jnp.ndarray  # [B, E] int32
    expert_arms: jnp.ndarray  # [B, E] int32
    lo: jnp.ndarray  # [B, 8] joint limits
    hi: jnp.ndarray  # [B, 8]
    sphere_lanes: jnp.ndarray  # [B, 4, L]: rows x, y, z of the sphere of touch lane a · S + s (the kernel's closed form)
    goal_active: jnp.ndarray  # [B, G] int32: level 1's units (GoalMemory.active; EventGoals)
    schedule_i: jnp.ndarray  # [B, 4, S] int32: rows appears_at, active_from, light_limit (EventMemory.schedule)
    schedule_f: jnp.ndarray  # [B, S]: light_probability (0 past the spheres: a pad never lights)


class StepShared(NamedTuple):
    """Inputs every program reads alike (one block for all)."""

    maps: jnp.ndarray  # [NC, S, C] float 0/1: sphere s's event map, pixel chunk · C + lane (EventGoals)


def auto_takes(system: ge.GoalExpertSystem) -> bool:
    """Whether STEP_KERNEL = "auto" runs this system in the kernel on a GPU (supported, and its goals in AUTO_GOALS)."""
    return unsupported(system) is None and type(system.goals) in AUTO_GOALS


def unsupported(system: ge.GoalExpertSystem) -> str | None:
    """Why the kernel cannot run this system (None: it can)."""
    if type(system.goals) not in (ge.TouchGoals, grail.EventGoals):  # a subclass may step otherwise
        return (f"goals {type(system.goals).__name__}: the kernel implements TouchGoals (chapter 5's DS and CS) and "
                "EventGoals (chapter 6)")
    if system.world.params.backend != "kinematic":
        return f"world backend {system.world.params.backend!r}: the kernel steps the kinematic world"
    c = system.spec.start_candidates
    if c & (c - 1):
        return f"start_candidates = {c}: the kernel needs a power of two"
    return None


class Shapes(NamedTuple):
    experts: int
    goals: int
    features: int
    history: int
    block: int
    rows: int  # touch rows (1 + candidates, padded)
    lanes: int  # touch lanes (2 arms × spheres, padded)
    spheres: int
    events: bool  # EventGoals (chapter 6)
    sphere_lanes: int  # spheres, padded (EventGoals; 1 otherwise)
    pixels: int  # level 1's pixels (EventGoals; 0 otherwise)
    chunks: int  # pixel chunks a pass goes over (ceil(pixels / PIXEL_CHUNK))
    chunk_rows: int  # the chunks the arrays hold (chunks, padded)


def shapes_of(system: ge.GoalExpertSystem) -> Shapes:
    s = system.spec
    n_spheres = system.world.params.n_spheres
    events = isinstance(system.goals, grail.EventGoals)
    pixels = int(system.goals.maps.shape[1]) if events else 0
    chunks = -(-pixels // PIXEL_CHUNK)
    return Shapes(lanes.padded(s.n_experts), lanes.padded(s.n_goals), lanes.padded(system.grid.n_units),
                  lanes.padded(2 * s.pei_window), lanes.padded(system.tps), lanes.padded(1 + s.start_candidates),
                  lanes.padded(2 * n_spheres), n_spheres, events, lanes.padded(n_spheres) if events else 1, pixels,
                  chunks, lanes.padded(chunks) if events else 1)


# -- conversions -------------------------------------------------------------------------------------------
def _pad(a, shape):
    return jnp.pad(a, [(0, n - m) for m, n in zip(a.shape, shape)])


def to_kernel(system: ge.GoalExpertSystem, st: ge.GoalExpertState, params: ge.GoalExpertParams):
    """(StepState without its pending action filled, StepParams) of a group's batched state and params."""
    sh = shapes_of(system)
    b = st.trials_done.shape[0]
    e, g = sh.experts, sh.goals
    ex = st.experts
    tr = st.trial
    i32 = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    mem = st.memory if sh.events else None
    clock = i32(mem.trials) if sh.events else jnp.zeros((b,), jnp.int32)
    trial_i = jnp.stack([i32(tr.goal), i32(tr.expert), i32(tr.t), i32(tr.learns), i32(st.trials_done),
                         i32(st.block.active_steps), clock, jnp.zeros((b,), jnp.int32)], axis=1)
    blk = st.block
    zeros4 = jnp.zeros((b, N_JOINTS), jnp.float32)
    block_i, block_f = [blk.goal, blk.expert, blk.success, blk.steps], [blk.signal]
    if sh.events:
        block_i += [blk.record["sphere"], blk.record["lit"], blk.record["winner"]]
        block_f += [blk.record["erm_from_irv"]]
    block_i, block_f = jnp.stack(block_i, axis=1), jnp.stack(block_f, axis=1)
    block_i = _pad(block_i, (b, lanes.padded(block_i.shape[1]), sh.block))
    block_f = _pad(block_f, (b, block_f.shape[1], sh.block))
    if sh.events:
        spheres = mem.spheres
        sphere_i = _pad(jnp.stack([i32(spheres.present), i32(spheres.lit), i32(spheres.lit_count)], axis=1),
                        (b, 4, sh.sphere_lanes))
        irv_w, irv_v = (to_chunks(a, sh) for a in (mem.goals.w, mem.goals.v))
        formed = _pad(i32(jax.vmap(goal_formation.formed)(mem.goals)), (b, g))
    else:
        sphere_i, irv_w, irv_v = jnp.zeros((b, 1, 1), jnp.int32), *(jnp.zeros((b, 1, 1, 1), jnp.float32),) * 2
        formed = jnp.zeros((b, 1), jnp.int32)
    state = StepState(
        actor_w=_pad(ex.actor_w, (b, e, N_JOINTS, sh.features)), actor_b=_pad(ex.actor_b, (b, e, N_JOINTS)),
        critic_w=_pad(ex.critic_w, (b, e, sh.features)), q=st.arms.q, v=st.arms.v,
        competence=_pad(st.competence, (b, e)), goal_q=_pad(st.goal_q, (b, g)), expert_q=_pad(st.expert_q, (b, g, e)),
        tp=_pad(st.tp, (b, g)), history=_pad(st.history.errors, (b, g, sh.history)),
        history_count=_pad(st.history.count, (b, g)), noise=tr.noise,
        trial_f=jnp.stack([tr.p_start, jnp.zeros((b,), jnp.float32)], axis=1), trial_i=trial_i,
        block_i=block_i, block_f=block_f, irv_w=irv_w, irv_v=irv_v, formed=formed, sphere_i=sphere_i,
        next_q=st.arms.q, next_v=st.arms.v, next_o=zeros4, next_o_noisy=zeros4, next_noise=zeros4,
        key=jnp.asarray(st.key, jnp.uint32), pending_candidates=jnp.zeros((b, system.spec.start_candidates, 2 * N_JOINTS)),
        pending_uniforms=jnp.zeros((b, 2)), pending_light=jnp.zeros((b, sh.sphere_lanes)))
    variant = params.variant if params.variant is not None else jax.tree.map(  # the spec's own, per replication
        lambda x: jnp.broadcast_to(jnp.asarray(x), (b,) + jnp.shape(x)), system.own_variant)
    p, pe = params, params.expert
    f32 = lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (b,))  # noqa: E731
    floats = jnp.stack([f32(x) for x in (pe.gamma, pe.lr_critic, pe.lr_actor, p.tau_goal, p.alpha_goal, p.tau_expert,
                                         p.alpha_expert, p.predictor_lr, p.noise_scale, p.noise_smoothing,
                                         p.competence_smoothing)] + [jnp.zeros((b,), jnp.float32)] * 5, axis=1)
    pei_mode = jnp.zeros((b,), jnp.int32) if p.pei_mode is None else jnp.broadcast_to(i32(p.pei_mode), (b,))
    given = i32(mem.given) if sh.events else jnp.zeros((b,), jnp.int32)
    ints = jnp.stack([i32(variant.decoupled), i32(variant.pe_signal), pei_mode, jnp.broadcast_to(i32(pe.learn_bias), (b,)),
                      given] + [jnp.zeros((b,), jnp.int32)] * 3, axis=1)
    if sh.events:
        sched = mem.schedule
        schedule_i = _pad(jnp.stack([i32(sched.appears_at), i32(sched.active_from), i32(sched.light_limit)], axis=1),
                          (b, 4, sh.sphere_lanes))
        schedule_f = _pad(jnp.asarray(sched.light_probability, jnp.float32), (b, sh.sphere_lanes))
        goal_active = _pad(i32(mem.goals.active), (b, g))
    else:
        schedule_i, schedule_f, goal_active = jnp.zeros((b, 1, 1), jnp.int32), jnp.zeros((b, 1)), jnp.zeros((b, 1), jnp.int32)
    world = system.world
    par = StepParams(floats=floats, ints=ints, goal_mask=_pad(i32(variant.goal_mask), (b, g)),
                     expert_mask=_pad(i32(variant.expert_mask), (b, e)), expert_arms=_pad(i32(variant.expert_arms), (b, e)),
                     lo=jnp.broadcast_to(world.lo, (b, 2 * N_JOINTS)), hi=jnp.broadcast_to(world.hi, (b, 2 * N_JOINTS)),
                     sphere_lanes=sphere_lanes(world, params.spheres, b, sh), goal_active=goal_active,
                     schedule_i=schedule_i, schedule_f=schedule_f)
    return state, par


def shared_of(system: ge.GoalExpertSystem) -> StepShared:
    """The inputs every program reads alike: the spheres' event maps in pixel chunks (EventGoals)."""
    sh = shapes_of(system)
    if not sh.events:
        return StepShared(maps=jnp.zeros((1, 1, 1), jnp.float32))
    maps = system.goals.maps.astype(jnp.float32)  # [S, pixels]
    return StepShared(maps=to_chunks(maps[None], sh, rows=sh.sphere_lanes)[0])


def to_chunks(a, sh: Shapes, rows: int | None = None):
    """[B, n, pixels] -> [B, chunk_rows, rows (default sh.goals), PIXEL_CHUNK], zero-padded: pixel j at chunk
    j // PIXEL_CHUNK, lane j % PIXEL_CHUNK."""
    b, n = a.shape[:2]
    rows = sh.goals if rows is None else rows
    a = _pad(a, (b, rows, sh.chunk_rows * PIXEL_CHUNK)).reshape(b, rows, sh.chunk_rows, PIXEL_CHUNK)
    return jnp.swapaxes(a, 1, 2)


def from_chunks(a, n: int, pixels: int):
    """to_chunks' inverse: [B, NC, rows, C] -> [B, n, pixels]."""
    b, nc, rows, c = a.shape
    return jnp.swapaxes(a, 1, 2).reshape(b, rows, nc * c)[:, :n, :pixels]


def sphere_lanes(world: icub_reach.ICubReach, spheres, b: int, sh: Shapes) -> jnp.ndarray:
    """[B, 4, L]: the centre (rows x, y, z; row 3 zero) of the sphere of each touch lane a · S + s (0 past 2 S), from
    the replications' spheres [B, S, 3] (None: the world's)."""
    spheres = jnp.broadcast_to(world.spheres if spheres is None else spheres, (b, sh.spheres, 3))
    per_lane = jnp.concatenate([spheres, spheres], axis=1)  # lane a · S + s: sphere s, either arm
    return _pad(jnp.swapaxes(per_lane, 1, 2), (b, 4, sh.lanes))


def from_kernel(system: ge.GoalExpertSystem, ks: StepState, st: ge.GoalExpertState) -> ge.GoalExpertState:
    """The group's GoalExpertState of the kernel's (st: the state the segment started from, for its shapes and
    the fields the kernel does not hold: the test key; TouchGoals' memory and record; EventGoals' given flag,
    schedule and level 1's active units)."""
    s = system.spec
    e, g, f, tps = s.n_experts, s.n_goals, system.grid.n_units, system.tps
    ti = ks.trial_i
    tr = st.trial
    trial = ge.Trial(goal=ti[:, GOAL].astype(tr.goal.dtype), expert=ti[:, EXPERT].astype(tr.expert.dtype),
                     t=ti[:, T].astype(tr.t.dtype), noise=ks.noise, p_start=ks.trial_f[:, 0],
                     learns=ti[:, LEARNS] > 0)
    bi, bf = ks.block_i[:, :, :tps], ks.block_f[:, :, :tps]
    record = st.block.record
    memory = st.memory
    sh = shapes_of(system)
    if sh.events:
        record = {"sphere": bi[:, B_SPHERE], "lit": bi[:, B_LIT], "winner": bi[:, B_WINNER],
                  "erm_from_irv": bf[:, B_ERM_FROM_IRV]}
        si = ks.sphere_i[:, :, :sh.spheres]
        spheres = icub_reach.SphereState(present=si[:, PRESENT] > 0, lit=si[:, LIT_NOW] > 0,
                                         lit_count=si[:, LIT_COUNT].astype(memory.spheres.lit_count.dtype))
        goals = memory.goals._replace(w=from_chunks(ks.irv_w, g, sh.pixels), v=from_chunks(ks.irv_v, g, sh.pixels))
        memory = memory._replace(goals=goals, spheres=spheres, trials=ti[:, CLOCK].astype(memory.trials.dtype))
    blk = st.block._replace(goal=bi[:, B_GOAL], expert=bi[:, B_EXPERT], success=bi[:, B_SUCCESS], steps=bi[:, B_STEPS],
                            signal=bf[:, B_SIGNAL], active_steps=ti[:, ACTIVE_STEPS], record=record)
    experts = actor_critic.ExpertState(ks.actor_w[:, :e, :, :f], ks.actor_b[:, :e], ks.critic_w[:, :e, :f])
    return st._replace(arms=icub_reach.ArmsState(ks.q, ks.v), experts=experts, competence=ks.competence[:, :e],
                       goal_q=ks.goal_q[:, :g], expert_q=ks.expert_q[:, :g, :e], tp=ks.tp[:, :g],
                       history=signals.ErrorHistory(ks.history[:, :g, :2 * s.pei_window], ks.history_count[:, :g]),
                       trial=trial, trials_done=ti[:, TRIALS_DONE], block=blk, memory=memory,
                       key=ks.key.astype(st.key.dtype))


# -- the kernel --------------------------------------------------------------------------------------------
def make_kernel(system: ge.GoalExpertSystem, learn: bool = True, *, randoms: str):
    """The body of one program (refs: StepState, StepInputs, StepParams, StepShared, then StepState out).
    learn=False: the next step's action alone (a segment's first step). randoms: RANDOMS' values."""
    s = system.spec
    sh = shapes_of(system)
    wp = system.world.params
    grid = system.grid
    ring = 2 * s.pei_window
    # world.kinematics = "closed_form": the touches computed in the kernel (no kinematics call between steps)
    chains = system.world.closed_form.chains if system.world.closed_form is not None else None
    n_state, n_in, n_par = len(StepState._fields), len(StepInputs._fields), len(StepParams._fields)
    n_shared = len(StepShared._fields)
    tps = system.tps

    def arm_angles(q, arm):
        """The moving arm's 4 joint angles as scalars (q [8], arm 0 right, 1 left)."""
        return tuple(lanes.lane(q, arm * N_JOINTS + j) for j in range(N_JOINTS))

    def features(q, arm):
        return lanes.grid_features(grid, arm_angles(q, arm), sh.features)

    def kernel(*refs):
        ins = StepState(*refs[:n_state])
        inp = StepInputs(*refs[n_state:n_state + n_in])
        par = StepParams(*refs[n_state + n_in:n_state + n_in + n_par])
        shared = StepShared(*refs[n_state + n_in + n_par:n_state + n_in + n_par + n_shared])
        out = StepState(*refs[n_state + n_in + n_par + n_shared:])
        pf, pi = par.floats[...], par.ints[...]
        num = lambda j: lanes.lane(pf, j)  # noqa: E731
        flag = lambda j: lanes.lane(pi, j)  # noqa: E731
        expert_params = actor_critic.ExpertParams(num(GAMMA), num(LR_CRITIC), num(LR_ACTOR), flag(LEARN_BIAS) > 0)
        expert_arms, expert_mask, goal_mask = par.expert_arms[...], par.expert_mask[...] > 0, par.goal_mask[...] > 0
        lo, hi = par.lo[...], par.hi[...]

        ti = ins.trial_i[...]
        goal, expert, t_done, learns_i, trials_done, active_steps, clock = (lanes.lane(ti, j) for j in range(7))
        q, v = ins.q[...], ins.v[...]
        noise, p_start = ins.noise[...], lanes.lane(ins.trial_f[...], 0)
        ab_all, competence = ins.actor_b[...], ins.competence[...]
        goal_q, expert_q, tp = ins.goal_q[...], ins.expert_q[...], ins.tp[...]
        history, history_count = ins.history[...], ins.history_count[...]
        k_written, new_rows = None, None
        if randoms == "kernel":  # the pending step's, drawn by the kernel before
            cands_now, uniforms_now, light_now = (ins.pending_candidates[...], ins.pending_uniforms[...],
                                                  ins.pending_light[...])
            key_now = (ins.key[0], ins.key[1])
        else:
            cands_now, uniforms_now, light_now = inp.candidates[...], inp.uniforms[...], inp.light[...]

        if learn:
            # the step judged: the pending action's new configuration (GoalExpertSystem.train_step)
            active = trials_done < tps
            learns = learns_i > 0
            arm = lanes.lane(expert_arms, expert)
            q_next, v_next = ins.next_q[...], ins.next_v[...]
            feat, feat_next = features(q, arm), features(q_next, arm)
            k = expert
            expert_w = actor_critic.ExpertState(out.actor_w[k], indexing.take(ab_all, k), out.critic_w[k])
            o, o_noisy = ins.next_o[...], ins.next_o_noisy[...]
            lane_l = lax.iota(jnp.int32, sh.lanes)
            row_r = lax.iota(jnp.int32, sh.rows)
            if chains is None:  # MJX's, from XLA
                touches = inp.touches[...]  # [R, L]
            else:  # the closed form here: the step's configuration (row 0) and the candidates (rows 1..C)
                n_c = s.start_candidates
                from_cands = jnp.sum(jnp.where((row_r[:, None] == 1 + lax.iota(jnp.int32, n_c)[None, :])[:, :, None],
                                               cands_now[None], 0.0), axis=1)  # [R, 8]
                configs = jnp.where((row_r == 0)[:, None], q_next[None, :], from_cands)
                touches = icub_lanes.closed_form_touch_rows(chains, configs, par.sphere_lanes[...], wp.sphere_radius,
                                                            sh.spheres)
            now = jnp.sum(jnp.where((row_r == 0)[:, None], touches, 0), axis=0)  # [L]
            if sh.events:  # EventGoals.step
                given = flag(GIVEN) > 0
                s_lane = lax.iota(jnp.int32, sh.sphere_lanes)
                spheres_i, sched_i = ins.sphere_i[...], par.schedule_i[...]
                present, lit_before, lit_count = (indexing.take(spheres_i, j) for j in (PRESENT, LIT_NOW, LIT_COUNT))
                touched = ((jnp.sum(jnp.where(lane_l[None, :] == arm * sh.spheres + s_lane[:, None], now[None, :], 0),
                                    axis=1) > 0) & (present > 0))
                given_achieved = lanes.lane(touched.astype(jnp.int32), goal) > 0
                limit = indexing.take(sched_i, LIGHT_LIMIT)  # icub_reach.light_spheres
                lit = (touched & (clock >= indexing.take(sched_i, ACTIVE_FROM)) & (light_now < par.schedule_f[...])
                       & ((limit == 0) | (lit_count < limit)))
                lit_now = jnp.where(active, lit.astype(jnp.int32), lit_before)
                lit_count = jnp.where(active, lit_count + lit.astype(jnp.int32), lit_count)
                event = (jnp.max(lit_now) > 0) & active

                def quiet(goal, formed):  # values computed from the operands (Triton's cond yields no literals)
                    zero = goal * 0
                    return zero > 0, zero, zero.astype(jnp.float32), formed

                def level1(goal, formed):
                    return icub_lanes.level1_event(sh.chunks, sh.goals, out.irv_w, out.irv_v, shared.maps, lit_now > 0,
                                                   goal, ~given, par.goal_active[...] > 0)

                matched, winner, erm, formed = lax.cond(event, level1, quiet, goal, ins.formed[...])
                reached = jnp.where(event, jnp.where(given, given_achieved, matched), given & given_achieved)
                ends = jnp.max(touched.astype(jnp.int32)) > 0
                record_i = (jnp.where(ends, lanes.first_true(touched), -1), event.astype(jnp.int32),
                            jnp.where(event, winner, -1))
                record_f = (jnp.where(event, erm, 0.0),)
            else:  # TouchGoals.step
                reached = jnp.sum(jnp.where(lane_l == arm * sh.spheres + goal, now, 0)) > 0
                ends = reached
                record_i, record_f = (), ()
            t = t_done + 1
            timeout = (~ends) & (t >= s.max_steps)
            done = ends | timeout
            outcome = reached.astype(jnp.float32)
            delta = actor_critic.td_error(outcome, lanes.value(expert_w, feat), lanes.value(expert_w, feat_next), ends,
                                          expert_params.gamma)
            gate = active.astype(jnp.float32) * learns.astype(jnp.float32)
            new = actor_critic.update(expert_w, feat, o, o_noisy, delta, expert_params, gate)
            out.actor_w[k] = new.actor_w
            out.critic_w[k] = new.critic_w
            k_written, new_rows = k, new
            ab_all = indexing.set_at(ab_all, k, new.actor_b)
            active_steps = active_steps + active.astype(jnp.int32)
            end = done & active

            # a trial's end (trial_end of train_step; each update gated by `end`)
            end_f = end.astype(jnp.float32) * learns.astype(jnp.float32)
            row, history_count = lanes.history_push_row(indexing.take(history, goal), history_count, goal,
                                                        jnp.abs(outcome - p_start), end & learns, ring)
            history = indexing.set_at(history, goal, row)
            pei = lanes.pei_row(row, lanes.lane(history_count, goal), flag(PEI_MODE), ring)
            signal = jnp.where(flag(PE_SIGNAL) > 0, signals.competence_pe(reached, p_start), pei)
            tp = predictors.tp_update(tp, goal, outcome, num(PREDICTOR_LR), end_f)
            goal_q = selector.update(goal_q, goal, signal, num(ALPHA_GOAL), end_f)
            decoupled = flag(DECOUPLED) > 0
            eq_row = selector.update(indexing.take(expert_q, goal), expert, outcome, num(ALPHA_EXPERT),
                                     end_f * decoupled.astype(jnp.float32))
            expert_q = indexing.set_at(expert_q, goal, eq_row)
            competence = indexing.add_at(competence, expert, end_f * num(COMPETENCE_SMOOTHING)
                                         * (outcome - indexing.take(competence, expert)))

            @pl.when(end)
            def _record():
                slot = lax.iota(jnp.int32, sh.block) == trials_done
                entries_i = (goal, expert, reached.astype(jnp.int32), t) + record_i
                entries_i += (jnp.zeros((), jnp.int32),) * (lanes.padded(len(entries_i)) - len(entries_i))
                out.block_i[...] = jnp.where(slot[None, :], lanes.vector(*entries_i)[:, None], ins.block_i[...])
                out.block_f[...] = jnp.where(slot[None, :], lanes.vector(signal, *record_f)[:, None], ins.block_f[...])

            # the next trial (EventGoals.next_trial: the schedule's clock, the spheres there, none lit) and its draw
            # and start (_new_trial; it learns unless its goal is GRAIL's and not formed yet, Goals.learns)
            if sh.events:
                clock = clock + end.astype(jnp.int32)
                present = jnp.where(end, (clock >= indexing.take(sched_i, APPEARS_AT)).astype(jnp.int32), present)
                lit_now = jnp.where(end, 0, lit_now)
                row = lax.iota(jnp.int32, 4)[:, None]
                out.sphere_i[...] = jnp.where(row == PRESENT, present[None, :], jnp.where(
                    row == LIT_NOW, lit_now[None, :], jnp.where(row == LIT_COUNT, lit_count[None, :], 0)))
                out.formed[...] = formed
            u = uniforms_now
            goal_new = selector.draw_from_uniform(lanes.lane(u, 0), goal_q, num(TAU_GOAL), mask=goal_mask)
            # TouchGoals: every trial learns (a constant: Triton's lowering takes no literal where a value may be)
            learns_new = (given | (lanes.lane(formed, goal_new) > 0)) if sh.events else None
            expert_drawn = selector.draw_from_uniform(lanes.lane(u, 1), indexing.take(expert_q, goal_new),
                                                      num(TAU_EXPERT), uniform=False if learns_new is None else ~learns_new,
                                                      mask=expert_mask)
            expert_new = jnp.where(decoupled, expert_drawn, goal_new).astype(jnp.int32)
            arm_new = lanes.lane(expert_arms, expert_new)
            cand_hits = jnp.max(jnp.where(((lane_l // sh.spheres) == arm_new)[None, :]
                                          & (lane_l < 2 * sh.spheres)[None, :], touches, 0), axis=1)  # [R]
            n_cand = s.start_candidates
            hits = jnp.sum(jnp.where(row_r[:, None] == 1 + lax.iota(jnp.int32, n_cand)[None, :], cand_hits[:, None], 0),
                           axis=0)  # [C]: candidate c's row 1 + c
            pick = lanes.first_true(hits == 0)
            cands = cands_now  # [C, 8]
            start = jnp.sum(jnp.where(lax.iota(jnp.int32, n_cand)[:, None] == pick, cands, 0.0), axis=0)  # [8]
            moving = (lax.iota(jnp.int32, 2 * N_JOINTS) // N_JOINTS) == arm_new
            fresh_q, fresh_v = jnp.where(moving, start, q_next), jnp.where(moving, 0.0, v_next)
            p_new = lanes.lane(tp, goal_new)

            # the committed state: reset where the trial ended, as it was where idle (keep)
            q_c = jnp.where(active, jnp.where(end, fresh_q, q_next), q)
            v_c = jnp.where(active, jnp.where(end, fresh_v, v_next), v)
            pending_noise = ins.next_noise[...]
            noise = jnp.where(active, jnp.where(end, 0.0, pending_noise), noise)
            p_start = jnp.where(active & end, p_new, p_start)
            goal = jnp.where(active & end, goal_new, goal)
            expert = jnp.where(active & end, expert_new, expert)
            learns_i = jnp.where(active & end, 1 if learns_new is None else learns_new.astype(jnp.int32), learns_i)
            t_done = jnp.where(active, jnp.where(end, 0, t), t_done)
            trials_done = trials_done + end.astype(jnp.int32)
            q, v = q_c, v_c
            out.q[...] = q
            out.v[...] = v
            out.actor_b[...] = ab_all
            out.competence[...] = competence
            out.goal_q[...] = goal_q
            out.expert_q[...] = expert_q
            out.tp[...] = tp
            out.history[...] = history
            out.history_count[...] = history_count
            out.noise[...] = noise
            out.trial_f[...] = lanes.vector(p_start, jnp.zeros((), jnp.float32))
            zi = jnp.zeros((), jnp.int32)
            out.trial_i[...] = lanes.vector(goal, expert, t_done, learns_i, trials_done, active_steps, clock, zi)

        # the next step's action (_act and the kinematic world's step, §1.2, §1.5, §4.1)
        arm = lanes.lane(expert_arms, expert)
        feat = features(q, arm)
        k = expert
        aw, cw = out.actor_w[k], out.critic_w[k]
        if k_written is not None:  # this program's own write of that row, not a read of it back
            aw = jnp.where(k == k_written, new_rows.actor_w, aw)
            cw = jnp.where(k == k_written, new_rows.critic_w, cw)
        expert_w = actor_critic.ExpertState(aw, indexing.take(ab_all, k), cw)
        o = lanes.actor_output(expert_w, feat)
        sd = num(NOISE_SCALE) * (1.0 - lanes.lane(competence, k))
        if randoms == "kernel":  # the next step's random numbers from its key (the key advances where active)
            k1, k2 = key_now
            if learn:
                a1, a2 = threefry.split_at(k1, k2, 0)
                k1, k2 = jnp.where(active, a1, k1), jnp.where(active, a2, k2)
            normal, pending_u, pending_c, pending_l = icub_lanes.draw_randoms(k1, k2, lo, hi, s.start_candidates,
                                                                              sh.sphere_lanes)
            out.key[...] = lanes.vector(k1, k2)
            out.pending_candidates[...] = pending_c
            out.pending_uniforms[...] = pending_u
            out.pending_light[...] = pending_l
        else:
            normal = inp.normal[...]
        noise_next = noise + num(NOISE_SMOOTHING) * (sd * normal - noise)
        o_noisy = actor_critic.noisy_command(o, noise_next)
        joint = lax.iota(jnp.int32, 2 * N_JOINTS)
        command = jnp.sum(jnp.where((joint % N_JOINTS)[:, None] == lax.iota(jnp.int32, N_JOINTS)[None, :],
                                    o_noisy[None, :], 0.0), axis=1)  # [8]: o^n of joint j % 4
        v_cmd = jnp.where(joint // N_JOINTS == arm, system.world.command_to_velocity(command), 0.0)
        moved = icub_reach.kinematic_step(icub_reach.ArmsState(q, v), v_cmd, lo, hi, wp)
        out.next_q[...] = moved.q
        out.next_v[...] = moved.v
        out.next_o[...] = o
        out.next_o_noisy[...] = o_noisy
        out.next_noise[...] = noise_next

    return kernel


def step_call(system: ge.GoalExpertSystem, learn: bool = True, interpret: bool = False, *, randoms: str):
    """(StepState, StepInputs, StepParams, StepShared) -> StepState: one pallas_call, one program per replication."""
    kernel = make_kernel(system, learn, randoms=randoms)

    def spec(a):
        return pl.BlockSpec((None, *a.shape[1:]), lambda i: (i,) + (0,) * (a.ndim - 1))

    def shared_spec(a):
        return pl.BlockSpec(a.shape, lambda i: (0,) * a.ndim)

    def call(ks: StepState, si: StepInputs, sp: StepParams, shared: StepShared) -> StepState:
        args = (*ks, *si, *sp, *shared)
        out = pl.pallas_call(
            kernel, grid=(ks.q.shape[0],), in_specs=[spec(a) for a in (*ks, *si, *sp)] + [shared_spec(a) for a in shared],
            out_specs=[spec(a) for a in ks],
            out_shape=[jax.ShapeDtypeStruct(a.shape, a.dtype) for a in ks],
            input_output_aliases={i: i for i in range(len(ks))}, interpret=interpret,
            compiler_params=pltriton.CompilerParams(num_warps=NUM_WARPS))(*args)
        return StepState(*out)

    return call


# -- the segment -------------------------------------------------------------------------------------------
def step_randoms(system: ge.GoalExpertSystem, key_data):
    """(the key after the step, k_next's uniforms [2] for the next trial's goal and expert, the step's
    normal [4], start candidates [C, 8] and lighting uniforms [S] (EventGoals.step's; [1] zero otherwise)) of one
    replication's step from its key, as train_step draws them."""
    key, k_noise, k_next = jax.random.split(jax.random.wrap_key_data(key_data), 3)
    k_goal, k_expert, _ = jax.random.split(k_next, 3)
    uniforms = jnp.stack([jax.random.uniform(k_goal), jax.random.uniform(k_expert)])
    normal = jax.random.normal(k_noise, (N_JOINTS,))
    sh = shapes_of(system)
    if sh.events:
        light = _pad(jax.random.uniform(jax.random.fold_in(k_noise, 1), (sh.spheres,)), (sh.sphere_lanes,))
    else:
        light = jnp.zeros((1,), jnp.float32)
    return jax.random.key_data(key), uniforms, normal, system._start_candidates(k_next), light


def touch_rows(world: icub_reach.ICubReach, next_q, cands, spheres, sh: Shapes) -> jnp.ndarray:
    """[B, R, L] int32: the touches of each replication's new configuration next_q [B, 8] (row 0) and of its start
    candidates cands [B, C, 8] (rows 1..C), with its own spheres [B, S, 3], in one kinematics call; lane a · S + s
    is arm a's fingertip in sphere s."""
    qs = jnp.concatenate([next_q[:, None, :], cands], axis=1)  # [B, 1 + C, 8]
    hit = jax.vmap(lambda qq, sph: jax.vmap(lambda c: world.touching(c, sph))(qq))(qs, spheres)
    b, rows = hit.shape[:2]
    return _pad(hit.reshape(b, rows, -1).astype(jnp.int32), (b, sh.rows, sh.lanes))


def check_supported(systems) -> None:
    """A ValueError naming the first system the kernel cannot run (before any compute)."""
    for name, system in systems.items():
        why = unsupported(system)
        if why is not None:
            raise ValueError(f"the chapter-5 step kernel cannot run group {name!r}: {why}")


def train_groups(systems: dict, states: dict, params: dict, interpret: bool | None = None,
                 steps_per_iteration: int = 1, randoms: str | None = None) -> dict:
    """A segment's training of the groups (name -> GoalExpertSystem, its batched GoalExpertState and
    GoalExpertParams) in one while_loop, as the engine's XLA loop steps them together (the reference:
    segment.train_until_done over GoalExpertSystem.train_step); steps_per_iteration control steps per loop
    iteration (a replication that has done its trials idles, unchanged, in the extra ones); randoms: where the
    random numbers are drawn (RANDOMS' values; None: RANDOMS)."""
    check_supported(systems)
    randoms = RANDOMS if randoms is None else randoms
    if randoms not in ("kernel", "xla"):
        raise ValueError(f"randoms = {randoms!r}: 'kernel' or 'xla'")
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    names = sorted(systems)
    parts = {}
    for g in names:
        system, sh = systems[g], shapes_of(systems[g])
        world, spheres = system.world, params[g].spheres
        b = states[g].trials_done.shape[0]
        if spheres is None:  # the world's own spheres for every replication (world.touching's default)
            spheres = jnp.broadcast_to(world.spheres, (b,) + world.spheres.shape)
        no_touches = jnp.zeros((b, sh.rows, sh.lanes), jnp.int32)
        if world.closed_form is None:
            touches_of = (lambda next_q, cands, world=world, spheres=spheres, sh=sh:  # noqa: E731
                          touch_rows(world, next_q, cands, spheres, sh))
        else:  # the kernel computes them (closed_form_touch_rows): the input unused
            touches_of = lambda next_q, cands, no_touches=no_touches: no_touches  # noqa: E731
        unused = StepInputs(no_touches, jnp.zeros((b, 1, 1)), jnp.zeros((b, 1)), jnp.zeros((b, 1)), jnp.zeros((b, 1)))
        parts[g] = (system, jax.vmap(lambda kd, system=system: step_randoms(system, kd)), touches_of, unused,
                    step_call(system, False, interpret, randoms=randoms), step_call(system, True, interpret, randoms=randoms),
                    shared_of(system))

    def first_action(g):
        """The segment's first action (the action-only kernel: with the random numbers drawn by XLA, the state's
        key's normal), the kernel's params and (XLA's random numbers) the numbers of the first step."""
        system, draw, _, unused, act, _, shared = parts[g]
        ks, sp = to_kernel(system, states[g], params[g])
        if randoms == "kernel":
            return act(ks, unused, sp, shared), sp, ()
        drawn = draw(ks.key)
        inputs = unused._replace(candidates=drawn[3], normal=drawn[2], light=drawn[4])
        return act(ks, inputs, sp, shared), sp, drawn

    started = {g: first_action(g) for g in names}
    kernel_params = {g: started[g][1] for g in names}

    def step(g, ks, drawn):
        """One control step of group g: its touches (MJX's, or none with the closed form in the kernel) and the
        kernel; with XLA's random numbers also those, drawn from the key in the step before (the key advances only
        where the replication is active, as train_step keeps it)."""
        system, draw, touches_of, unused, _, learn, shared = parts[g]
        if randoms == "kernel":
            return learn(ks, unused._replace(touches=touches_of(ks.next_q, ks.pending_candidates)), kernel_params[g],
                         shared), ()
        key_after, uniforms, _, cands, light = drawn
        active = ks.trial_i[:, TRIALS_DONE] < system.tps
        ks = ks._replace(key=jnp.where(active[:, None], key_after, ks.key))
        drawn_next = draw(ks.key)  # the next step's: its normal enters this kernel's action
        ks = learn(ks, StepInputs(touches_of(ks.next_q, cands), cands, uniforms, drawn_next[2], light), kernel_params[g],
                   shared)
        return ks, drawn_next

    def body(c):
        for _ in range(steps_per_iteration):
            c = {g: step(g, *c[g]) for g in names}
        return c

    def cond(c):
        return jnp.any(jnp.stack([jnp.any(c[g][0].trial_i[:, TRIALS_DONE] < systems[g].tps) for g in names]))

    done = lax.while_loop(cond, body, {g: (started[g][0], started[g][2]) for g in names})
    return {g: from_kernel(systems[g], done[g][0], states[g]) for g in names}


def train_segment(system: ge.GoalExpertSystem, st: ge.GoalExpertState, params: ge.GoalExpertParams,
                  interpret: bool | None = None, steps_per_iteration: int = 1, randoms: str | None = None
                  ) -> ge.GoalExpertState:
    """One group's training segment (train_groups of that group alone)."""
    return train_groups({"g": system}, {"g": st}, {"g": params}, interpret, steps_per_iteration, randoms)["g"]

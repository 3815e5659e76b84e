"""The chapter-3 training segment as one Pallas kernel: one program per replication runs its own
while_loop over steps until it has done the segment's trials (models.md §2.1-2.4;
docs/fused_segment_kernel.md, "Chapter 3").

The step is the reference's (`DopamineSystem.train_step`, systems/dopamine.py) in padded per-lane form
(`imjax.kernels.lanes`). The world, the eye's actor-critic (98 or 196 inputs) and the small numbers live
in registers; the arm's 4,802 × 4 actor-critic weights and the event predictors' 2,450 weights each are
tiles in global memory, read and written a chunk of rows at a time:

- the arm's input is (α, β) on 7 × 7 × the hand's offset on 7 × 7 × the touch flag's two copies, so its
  weights are, per output (3 actor, 1 critic) and flag copy, a 64 × 64 tile (angle unit × offset unit,
  49 × 49 used) and a chunk's activations one outer product of two short activation vectors;
- an event predictor's input is two 35 × 35 grids (offset x × planned Δx, offset y × planned Δy): two
  64 × 64 tiles (35 × 35 used) per predictor.

Work the reference does but whose result is known is skipped, exactly: a flag copy whose weight is 0
(the default "copies" coding leaves one copy 0; the hand off the retina leaves both 0) adds nothing to
a product and its update is 0; the predictors of the conditions that do not learn them (extrinsic,
sub-tasks) keep their initial zero weights, so P = σ(b); the evaluation-only extra step of §2.3 matters
only where an intrinsic trial times out. Random numbers are the reference's stream
(`imjax.kernels.threefry`), so a kernel trajectory equals the reference's until float rounding (the
order of sums, exp) tips a discrete event.

`train_groups(systems, states, params, trials)` converts each group's batched `DopamineState` to the
kernel's padded arrays (a layout both set-ups share: set-up 1 leaves the distractor's eye lanes and
predictor slot at 0, and whether a replication has the distractor is one of its numbers), runs all the
groups' replications in one kernel launch (interpret mode on a CPU) and converts back.
"""

from __future__ import annotations

import dataclasses
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.core import actor_critic, indexing, rbf
from imjax.envs import arm2d
from imjax.kernels import lanes, threefry
from imjax.systems import dopamine as d

TILE = 64  # lanes of a tile's axis: the 7 × 7 grids' 49 units, the 35-unit axes of the event grids
EYE_PART = 2 * TILE  # an object's eye input: two flag copies of the 7 × 7 offset grid
EYE_LANES = 2 * EYE_PART  # food and distractor (zeros in set-up 1)
# the kernel's predictor slots: fovea on food, fovea on the distractor (set-up 2 only), touch; a set-up's
# predictors (systems/dopamine.py order) by slot
N_SLOTS = 3
SLOTS = {False: (0, 2), True: (0, 1, 2)}
ARM_OUTPUTS = 4  # rows of the arm's weight tiles: Δα, Δβ, grasp (actor), V (critic)
N_WORLD_F, N_INTS, N_PENDING, N_BIAS, N_FLOAT_PARAMS, N_INT_PARAMS = 8, 8, 16, 8, 16, 16

# the per-axis grids of the event predictors' 2-D grid (models.md §2.3): offset rows, planned columns
EVENT_OFFSET_AXIS = rbf.RBFGrid(d.EVENT_GRID.lo[:1], d.EVENT_GRID.hi[:1], d.EVENT_GRID.sizes[:1])
EVENT_PLANNED_AXIS = rbf.RBFGrid(d.EVENT_GRID.lo[1:], d.EVENT_GRID.hi[1:], d.EVENT_GRID.sizes[1:])


class KernelLayout(NamedTuple):
    """How the kernel maps onto the GPU (speed only: every layout gives the same arrays): warps per program,
    tile rows read and written at once (a power of two dividing 64)."""

    num_warps: int = 1
    row_chunk: int = 8

    @classmethod
    def parse(cls, text: str) -> KernelLayout:
        """'WARPS[,CHUNK]', e.g. '4,16'."""
        try:
            layout = cls(*(int(v) for v in text.split(",")))
        except (ValueError, TypeError):
            raise ValueError(f"kernel layout {text!r}: expected WARPS[,CHUNK]") from None
        return layout.checked(f"kernel layout {text!r}: ")

    def checked(self, context: str = "") -> KernelLayout:
        if self.num_warps < 1 or self.num_warps & (self.num_warps - 1):
            raise ValueError(f"{context}num_warps = {self.num_warps} must be a power of two")
        if self.row_chunk < 1 or TILE % self.row_chunk or self.row_chunk & (self.row_chunk - 1):
            raise ValueError(f"{context}row_chunk = {self.row_chunk} must be a power of two dividing {TILE}")
        return self

    def text(self) -> str:
        return f"{self.num_warps},{self.row_chunk}"


# the layout in force: 4 warps, 16-row chunks, the fastest of the three timed at batch 360 on an H200 (sequential
# step 36.6 µs against 45.3 µs for 2,8 and 56.8 µs for 1,8: docs/bench/history.md, "Chapter 3 — GPU"); a
# chapter-3 group has at most a few hundred replications, so occupancy does not bind and the GPU decides
LAYOUT_ENV = "IMJAX_CH3_KERNEL_LAYOUT"
LAYOUT = KernelLayout(4, 16)
if os.environ.get(LAYOUT_ENV):  # a layout chosen without editing the code (scripts/device/full_runs.sh)
    try:
        LAYOUT = KernelLayout.parse(os.environ[LAYOUT_ENV])
    except ValueError as e:
        raise ValueError(f"{LAYOUT_ENV}: {e}") from None


class KernelState(NamedTuple):
    """A group's replication state as padded [B, ...] arrays (the kernel's in/out buffers)."""

    arm_w: jnp.ndarray  # [B, 4, 2, 64, 64] (output, flag copy, angle unit, offset unit)
    pred_w: jnp.ndarray  # [B, 3, 2, 64, 64] (predictor slot, x / y grid, offset unit, planned unit)
    eye_w: jnp.ndarray  # [B, 4, 256] actor rows 0-1, critic row 2, row 3 zero; lanes (object, flag copy, unit)
    bias: jnp.ndarray  # [B, 8]: eye actor 0-1, arm actor 2-4, predictor slots 5-7
    world_f: jnp.ndarray  # [B, 8]: α, β, eye x, y, food x, y, grip x, y
    ints: jnp.ndarray  # [B, 8] int32: held, steps, eaten, fallen, pending valid, trials done, block eaten, block steps
    pending: jnp.ndarray  # [B, 16]: per predictor slot e, lanes 5e..5e+4: offset x, y, planned x, y, P_{t-1}
    block_f: jnp.ndarray  # [B, 4]: the segment's event reinforcements per predictor slot
    key: jnp.ndarray  # [B, 2] uint32


class KernelParams(NamedTuple):
    floats: jnp.ndarray  # [B, 16]: γ, η_c, η_a, eye noise, arm noise, γ_p, η_p, Re, grasp cost, hand r, fovea r, mouth ×4
    ints: jnp.ndarray  # [B, 8] int32: condition, snap, flag rbf, off-retina clip, grasp noise, distractor (set-up 2)


def _eye_to_lanes(w, parts: int):
    """[..., parts · 2 · 49] (reference order) -> [..., 256] (the distractor's lanes 0 in set-up 1)."""
    n = d.OFFSET_GRID.n_units
    w = w.reshape(*w.shape[:-1], parts, 2, n)
    return lanes.pad_last(lanes.pad_last(w, TILE).reshape(*w.shape[:-3], parts * EYE_PART), EYE_LANES)


def _eye_from_lanes(w, parts: int):
    n = d.OFFSET_GRID.n_units
    w = w[..., :parts * EYE_PART]
    return w.reshape(*w.shape[:-1], parts, 2, TILE)[..., :n].reshape(*w.shape[:-1], parts * 2 * n)


def _to_slots(x, slots, axis: int = 1):
    """A set-up's per-predictor array [B, n_events, ...] -> [B, 3, ...] by slot (zeros elsewhere)."""
    shape = list(x.shape)
    shape[axis] = N_SLOTS
    return jnp.zeros(shape, x.dtype).at[(slice(None),) * axis + (jnp.asarray(slots),)].set(x)


def _tiles(w, n_rows: int, n_cols: int, lead: int):
    """[..., lead · n_rows · n_cols] -> [..., lead, 64, 64] zero-padded tiles."""
    w = w.reshape(*w.shape[:-1], lead, n_rows, n_cols)
    pad = [(0, 0)] * (w.ndim - 2) + [(0, TILE - n_rows), (0, TILE - n_cols)]
    return jnp.pad(w, pad)


def _untiles(t, n_rows: int, n_cols: int):
    """The inverse of _tiles: [..., lead, 64, 64] -> [..., lead · n_rows · n_cols]."""
    t = t[..., :n_rows, :n_cols]
    return t.reshape(*t.shape[:-3], t.shape[-3] * n_rows * n_cols)


def to_kernel(system: d.DopamineSystem, st: d.DopamineState, params: d.DopamineParams):
    """Batched DopamineState + DopamineParams -> (KernelState, KernelParams), in the layout both set-ups share."""
    b = st.trials_done.shape[0]
    distractor = system.spec.world.distractor
    slots = SLOTS[distractor]
    parts = 2 if distractor else 1
    na, no = d.ANGLE_GRID.n_units, d.OFFSET_GRID.n_units
    ne_r, ne_c = d.EVENT_GRID.sizes
    f32, i32 = jnp.float32, jnp.int32
    eye = jnp.concatenate([_eye_to_lanes(st.eye.actor_w, parts), _eye_to_lanes(st.eye.critic_w, parts)[:, None],
                           jnp.zeros((b, 1, EYE_LANES), f32)], axis=1)
    arm = jnp.concatenate([_tiles(st.arm.actor_w, na, no, 2), _tiles(st.arm.critic_w, na, no, 2)[:, None]], axis=1)
    w, p, blk = st.world, st.pending, st.block
    pred_b = _to_slots(st.pred_b, slots)
    bias = lanes.columns(*(st.eye.actor_b[:, j] for j in range(2)), *(st.arm.actor_b[:, j] for j in range(3)),
                         *(pred_b[:, e] for e in range(N_SLOTS)), n=N_BIAS)
    pend = jnp.concatenate([p.offset, p.planned, p.prediction[..., None]], axis=-1)
    state = KernelState(
        arm_w=arm, pred_w=_to_slots(_tiles(st.pred_w, ne_r, ne_c, 2), slots), eye_w=eye, bias=bias,
        world_f=jnp.concatenate([w.q, w.eye, w.food, w.grip], axis=-1),
        ints=lanes.columns(*(x.astype(i32) for x in (w.held, w.steps, w.eaten, w.fallen, p.valid, st.trials_done,
                                                       blk.eaten, blk.active_steps)), n=N_INTS),
        pending=lanes.pad_last(_to_slots(pend, slots).reshape(b, -1), N_PENDING),
        block_f=lanes.pad_last(_to_slots(blk.reward_events, slots), 4), key=st.key)
    bc = lambda x: jnp.broadcast_to(jnp.asarray(x, f32), (b,))  # noqa: E731
    g, c, e = params.geometry, params.codings, params.expert
    floats = lanes.columns(*(bc(x) for x in (e.gamma, e.lr_critic, e.lr_actor, params.eye_noise, params.arm_noise,
                                             params.predictor_gamma, params.predictor_lr, params.reward_eat,
                                             params.grasp_cost, g.hand_radius, g.fovea_radius)),
                           *(g.mouth[:, j] for j in range(4)), n=N_FLOAT_PARAMS)
    ints = lanes.columns(*(jnp.broadcast_to(jnp.asarray(x, i32), (b,)) for x in
                           (params.condition, g.snap, c.flag_rbf, c.off_retina_clip,
                            c.grasp_noise.astype(i32) + 2 * c.grasp_change.astype(i32), distractor,
                            e.learn_bias, c.predictor_bias, c.displacement_before_noise)),
                         n=N_INT_PARAMS)
    return state, KernelParams(floats, ints)


def from_kernel(system: d.DopamineSystem, ks: KernelState, st: d.DopamineState) -> d.DopamineState:
    """The kernel's arrays -> the batched DopamineState (st gives the test keys)."""
    b = st.trials_done.shape[0]
    distractor = system.spec.world.distractor
    slots = jnp.asarray(SLOTS[distractor])
    parts = 2 if distractor else 1
    na, no = d.ANGLE_GRID.n_units, d.OFFSET_GRID.n_units
    ne_r, ne_c = d.EVENT_GRID.sizes
    eye = actor_critic.ExpertState(_eye_from_lanes(ks.eye_w[:, :2], parts), ks.bias[:, 0:2],
                                   _eye_from_lanes(ks.eye_w[:, 2], parts))
    arm = actor_critic.ExpertState(_untiles(ks.arm_w[:, :3], na, no), ks.bias[:, 2:5], _untiles(ks.arm_w[:, 3], na, no))
    i, wf = ks.ints, ks.world_f
    world = st.world._replace(q=wf[:, 0:2], eye=wf[:, 2:4], food=wf[:, 4:6], grip=wf[:, 6:8], held=i[:, 0] > 0,
                              steps=i[:, 1], eaten=i[:, 2] > 0, fallen=i[:, 3] > 0)
    pend = ks.pending[:, :5 * N_SLOTS].reshape(b, N_SLOTS, 5)[:, slots]
    pending = d.Pending(pend[..., 0:2], pend[..., 2:4], pend[..., 4], i[:, 4] > 0)
    block = d.Block(i[:, 6], ks.block_f[:, slots], i[:, 7])
    return st._replace(key=ks.key, world=world, eye=eye, arm=arm, pred_w=_untiles(ks.pred_w[:, slots], ne_r, ne_c),
                       pred_b=ks.bias[:, 5 + slots], pending=pending, trials_done=i[:, 5], block=block)


# -- the world in scalars (envs/eye_arm.py, models.md §2.1) ----------------------------------------

class _World(NamedTuple):
    q0: jnp.ndarray
    q1: jnp.ndarray
    e0: jnp.ndarray
    e1: jnp.ndarray
    f0: jnp.ndarray
    f1: jnp.ndarray
    g0: jnp.ndarray
    g1: jnp.ndarray
    held: jnp.ndarray  # bool
    steps: jnp.ndarray  # int32


class _Sensors(NamedTuple):
    food: tuple  # food − e
    food_seen: jnp.ndarray
    distractor: tuple
    distractor_seen: jnp.ndarray
    hand: tuple  # hand − e
    hand_seen: jnp.ndarray
    hand_minus_food: tuple
    fovea_food: jnp.ndarray
    fovea_distractor: jnp.ndarray
    touch: jnp.ndarray


def _near(ax, ay, bx, by, distance):
    dx, dy = ax - bx, ay - by
    return dx * dx + dy * dy <= distance * distance


def _inside(x, y, rect):
    x0, x1, y0, y1 = rect
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def make_kernel(spec: d.DopamineSpec, trials_per_segment: int, row_chunk: int):
    """The kernel body for one program (refs: KernelState, KernelParams, then KernelState out); whether a
    replication has the distractor (set-up 2) is its own number, so both set-ups run in one launch."""
    wp = spec.world
    n_ev = N_SLOTS
    n_eye = EYE_LANES
    rows = row_chunk
    arm_chunks = -(-d.ANGLE_GRID.n_units // rows)  # chunks of tile rows that hold units
    event_chunks = -(-EVENT_OFFSET_AXIS.n_units // rows)
    n_state = len(KernelState._fields)
    table = wp.table
    dc = wp.distractor_centre

    def over_chunks(n, body, init):
        return lax.fori_loop(0, n, body, init)

    def sensors(w: _World, fovea_r, touch_r, distractor) -> _Sensors:
        """eye_arm.sensors; the distractor's seen and fovea flags False without it (set-up 1)."""
        hx, hy = arm2d.hand_xy(w.q0, w.q1)
        on_retina = lambda x, y: (jnp.abs(x) <= wp.retina_half) & (jnp.abs(y) <= wp.retina_half)  # noqa: E731
        food = (w.f0 - w.e0, w.f1 - w.e1)
        hand = (hx - w.e0, hy - w.e1)
        dist = (jnp.float32(dc[0]) - w.e0, jnp.float32(dc[1]) - w.e1)
        d_seen = distractor & on_retina(*dist)
        d_fovea = distractor & _near(jnp.float32(dc[0]), jnp.float32(dc[1]), w.e0, w.e1, fovea_r + wp.distractor_radius)
        return _Sensors(food, on_retina(*food), dist, d_seen, hand, on_retina(*hand), (hx - w.f0, hy - w.f1),
                        _near(w.f0, w.f1, w.e0, w.e1, fovea_r + wp.food_radius), d_fovea,
                        _near(hx, hy, w.f0, w.f1, touch_r))

    def motion(w: _World, eye_d, joint_d):
        """eye_arm._motion -> (eye x, y, joints q0, q1, hand before (x, y), hand after (x, y))."""
        x0, x1, y0, y1 = table
        ex = jnp.clip(w.e0 + jnp.clip(eye_d[0], -wp.eye_max_step, wp.eye_max_step), x0, x1)
        ey = jnp.clip(w.e1 + jnp.clip(eye_d[1], -wp.eye_max_step, wp.eye_max_step), y0, y1)
        q0 = jnp.clip(w.q0 + joint_d[0], arm2d.JOINT_LO, arm2d.JOINT_HI)
        q1 = jnp.clip(w.q1 + joint_d[1], arm2d.JOINT_LO, arm2d.JOINT_HI)
        return ex, ey, q0, q1, arm2d.hand_xy(w.q0, w.q1), arm2d.hand_xy(q0, q1)

    def world_step(w: _World, eye_d, joint_d, grasp, touch_r, snap, mouth):
        """eye_arm.step -> (world, eaten, fallen, moved eye (x, y), moved hand (x, y))."""
        ex, ey, q0, q1, (hbx, hby), (hx, hy) = motion(w, eye_d, joint_d)
        touching = _near(hbx, hby, w.f0, w.f1, touch_r)
        takes = grasp & ~w.held & touching
        held = grasp & (w.held | touching)
        g0 = jnp.where(takes, jnp.where(snap, 0.0, w.f0 - hbx), w.g0)
        g1 = jnp.where(takes, jnp.where(snap, 0.0, w.f1 - hby), w.g1)
        f0 = jnp.where(held, hx + g0, w.f0)
        f1 = jnp.where(held, hy + g1, w.f1)
        eaten = held & _inside(f0, f1, mouth)
        fallen = ~held & ~_inside(f0, f1, table)
        new = _World(q0, q1, ex, ey, f0, f1, g0, g1, held, w.steps + 1)
        return new, eaten, fallen, (ex - w.e0, ey - w.e1), (hx - hbx, hy - hby)

    def reset(k1, k2, touch_r, fovea_r, zf) -> _World:
        """eye_arm.reset from the reset key's stream (split 3: food, arm candidates, eye candidates); zf: a
        traced 0.0 (a cond's branch may not return constants in Triton)."""
        x0, x1, y0, y1 = table
        kf, ka, ke = (threefry.split_at(k1, k2, i) for i in range(3))
        fx = x0 + (x1 - x0) * threefry.uniform_at(*kf, jnp.uint32(0))
        fy = y0 + (y1 - y0) * threefry.uniform_at(*kf, jnp.uint32(1))
        n = wp.start_candidates
        even = 2 * lax.iota(jnp.uint32, n)
        ca = arm2d.JOINT_LO + (arm2d.JOINT_HI - arm2d.JOINT_LO) * threefry.uniform_at(*ka, even)
        cb = arm2d.JOINT_LO + (arm2d.JOINT_HI - arm2d.JOINT_LO) * threefry.uniform_at(*ka, even + 1)
        hx, hy = arm2d.hand_xy(ca, cb)
        pick = lanes.first_true(_inside(hx, hy, table) & ~_near(hx, hy, fx, fy, touch_r))
        cx = x0 + (x1 - x0) * threefry.uniform_at(*ke, even)
        cy = y0 + (y1 - y0) * threefry.uniform_at(*ke, even + 1)
        pick_e = lanes.first_true(~_near(fx, fy, cx, cy, fovea_r + wp.food_radius))
        at = lanes.lane
        return _World(at(ca, pick), at(cb, pick), at(cx, pick_e), at(cy, pick_e), fx, fy, zf, zf, zf > 0.0,
                      zf.astype(jnp.int32))

    def flag_weights(touch, flag_rbf):
        """dopamine.flag_weights: (1 − f, f), or the RBF activations of f over the centres {0, 1}."""
        f = touch.astype(jnp.float32)
        r0, r1 = (lanes.grid_at(d.FLAG_GRID, (f,), jnp.int32(u)) for u in range(2))
        return jnp.where(flag_rbf, r0, 1.0 - f), jnp.where(flag_rbf, r1, f)

    def eye_features(sens: _Sensors, fw):
        """dopamine.eye_features on E lanes: lane = object · 128 + flag copy · 64 + offset unit."""
        lane = lax.iota(jnp.int32, n_eye)
        part, copy, unit = lane // EYE_PART, (lane // TILE) % 2, lane % TILE
        ox = jnp.where(part == 0, sens.food[0], sens.distractor[0])
        oy = jnp.where(part == 0, sens.food[1], sens.distractor[1])
        seen = jnp.where(part == 0, sens.food_seen, sens.distractor_seen).astype(jnp.float32)
        return lanes.grid_at(d.OFFSET_GRID, (ox, oy), unit) * seen * jnp.where(copy == 0, fw[0], fw[1])

    def arm_copy_weights(sens: _Sensors, fw, clip):
        """The two flag copies' weights of dopamine.arm_features, 0 where the hand is off the retina (zero mode)."""
        gate = (sens.hand_seen | clip).astype(jnp.float32)
        return fw[0] * gate, fw[1] * gate

    def arm_chunk(q0, q1, offset_act, weight, i):
        """The arm input's tile rows [i · rows, (i + 1) · rows) of one flag copy: angle × offset activations."""
        angle = lanes.grid_at(d.ANGLE_GRID, (q0, q1), lax.iota(jnp.int32, rows) + i * rows)
        return angle[:, None] * offset_act[None, :] * weight

    def event_chunk(offset, planned, i):
        """An event grid's tile rows [i · rows, (i + 1) · rows): offset × planned activations (§2.3)."""
        a = lanes.grid_at(EVENT_OFFSET_AXIS, (offset,), lax.iota(jnp.int32, rows) + i * rows)
        return a[:, None] * lanes.grid_features(EVENT_PLANNED_AXIS, (planned,), TILE)[None, :]

    def kernel(*refs):
        ins = KernelState(*refs[:n_state])
        par = KernelParams(*refs[n_state:n_state + 2])
        outs = KernelState(*refs[n_state + 2:])
        pf = [par.floats[j] for j in range(15)]
        gamma, lr_c, lr_a, eye_noise, arm_noise, p_gamma, p_lr, reward_eat, grasp_cost, hand_r, fovea_r = pf[:11]
        mouth = tuple(pf[11:15])
        condition = par.ints[0]
        snap, flag_rbf, clip, _, distractor, actor_bias, pred_bias, before_noise = (par.ints[j] > 0 for j in range(1, 9))
        grasp_noise, grasp_change = par.ints[4] == 1, par.ints[4] == 2  # GRASP_ERRORS "noise", "change"
        live = (True, distractor, True)  # the predictor slots this replication has
        learns = condition == d.INTRINSIC  # the other conditions leave the predictors at 0
        touch_r = hand_r + wp.food_radius
        arm_ref, pw_ref = outs.arm_w, outs.pred_w  # aliased to the inputs: read and written in place

        def act(k1, k2, o_e, o_a):
            """DopamineSystem.act from the actors' outputs: noise, the grasp, the commands (after and before
            the noise)."""
            (e1, e2), (a1, a2) = threefry.split2(k1, k2)
            noise = lambda kk, j: jnp.maximum(-1.0, threefry.uniform_at(*kk, jnp.uint32(j)) * 2.0 - 1.0)  # noqa: E731
            o_e_n = [jnp.clip(o_e[j] + noise((e1, e2), j) * eye_noise, 0.0, 1.0) for j in range(2)]
            n_a = [noise((a1, a2), j) * arm_noise for j in range(3)]
            grasp = o_a[2] + n_a[2] > 0.5
            o_a_n = [jnp.clip(o_a[j] + n_a[j], 0.0, 1.0) for j in range(3)]
            binary = grasp.astype(jnp.float32)
            change = o_a[2] + (binary - (o_a[2] > 0.5).astype(jnp.float32))  # binary(o + noise) − binary(o)
            o_a_n[2] = jnp.where(grasp_noise, o_a_n[2], jnp.where(grasp_change, change, binary))
            eye_cmd = lambda os: [(2.0 * o - 1.0) * spec.eye_range for o in os]  # noqa: E731
            joint_cmd = lambda os: [(2.0 * o - 1.0) * spec.joint_range for o in os]  # noqa: E731
            return o_e_n, o_a_n, eye_cmd(o_e_n), joint_cmd(o_a_n[:2]), grasp, (eye_cmd(o_e), joint_cmd(o_a[:2]))

        def planned_moves(w: _World, moved_eye, moved_hand, command):
            """DopamineSystem.planned_moves: the executed moves, or those of the command before its noise."""
            ex, ey, _, _, (hbx, hby), (hx, hy) = motion(w, *command)
            cmd_eye, cmd_hand = (ex - w.e0, ey - w.e1), (hx - hbx, hy - hby)
            pick = lambda c, m: tuple(jnp.where(before_noise, a, b) for a, b in zip(c, m))  # noqa: E731
            return pick(cmd_eye, moved_eye), pick(cmd_hand, moved_hand)

        def event_args(sens: _Sensors, eye_move, hand_move):
            """DopamineSystem.event_arguments as a tuple of (offset (x, y), planned (x, y)) per predictor slot."""
            return ((sens.food, eye_move), (sens.distractor, eye_move), (sens.hand_minus_food, hand_move))

        def events(sens: _Sensors):
            return [r.astype(jnp.float32) for r in (sens.fovea_food, sens.fovea_distractor, sens.touch)]

        def arm_products(q0, q1, sens, cw, outputs, zf, coef=None):
            """Σ W_j · x over the flag copies with a non-zero weight, for the outputs j listed; with coef ([4]
            per output), the update W_j += c_j · x written back instead. The copies are a loop (one body in
            the program, not two)."""
            off = lanes.grid_features(d.OFFSET_GRID, sens.hand, TILE)

            def per_copy(f, sums):
                weight = jnp.where(f == 0, cw[0], cw[1])

                def chunk(i, acc):
                    x = arm_chunk(q0, q1, off, weight, i)
                    if coef is None:
                        return tuple(a + jnp.sum(arm_ref[idx(j), f, i] * x) for a, j in zip(acc, outputs))
                    for j in outputs:
                        arm_ref[idx(j), f, i] = arm_ref[idx(j), f, i] + coef[j] * x
                    return acc

                return lax.cond(weight != 0.0, lambda: over_chunks(arm_chunks, chunk, sums), lambda: sums)

            idx = lanes.traced_index(jnp.zeros((), jnp.int32))
            return list(lax.fori_loop(idx(0), idx(2), per_copy, tuple([zf] * len(outputs))))

        def predictor_sweep(args, zf, coef=None):
            """Over the predictor slots e and their two grids g (one loop body; slot 1, the distractor's, only where
            there is one): with coef None, [4] Σ W_e · a(args_e); else W_e += coef_e · a(args_e) written back."""
            inputs = _grid_inputs(args)
            lane4 = lax.iota(jnp.int32, 4)
            idx = lanes.traced_index(jnp.zeros((), jnp.int32))

            def per_grid(k, acc):  # k = 2e + g
                e = k // 2
                ox, px = lanes.lane(inputs[0], k), lanes.lane(inputs[1], k)
                c_e = None if coef is None else lanes.lane(coef, e)

                def chunk(i, total):
                    a = event_chunk(ox, px, i)
                    if coef is None:
                        return total + jnp.sum(pw_ref[e, k % 2, i] * a)
                    pw_ref[e, k % 2, i] = pw_ref[e, k % 2, i] + c_e * a
                    return total

                total = lax.cond((e != 1) | distractor, lambda: over_chunks(event_chunks, chunk, zf), lambda: zf)
                return acc + jnp.where(lane4 == e, total, 0.0)

            return lax.fori_loop(idx(0), idx(2 * n_ev), per_grid, zf + jnp.zeros((4,), jnp.float32))

        def step(c):
            w: _World = c["world"]
            k_next, k_act, k_eval, k_reset = (threefry.split_at(c["k1"], c["k2"], i) for i in range(4))
            zf = c["trials_done"].astype(jnp.float32) * 0.0  # a traced 0.0: what a cond's untaken branch returns
            sens = sensors(w, fovea_r, touch_r, distractor)
            fw = flag_weights(sens.touch, flag_rbf)
            x_eye = eye_features(sens, fw)
            cw = arm_copy_weights(sens, fw, clip)
            ew, eb, ab = c["eye_w"], c["eye_b"], c["arm_b"]
            eye_rows = [lanes.lane_dot(indexing.take(ew, j), x_eye) for j in range(3)]
            y0, y1, y2, v_arm = arm_products(w.q0, w.q1, sens, cw, (0, 1, 2, 3), zf)
            o_e = [jax.nn.sigmoid(eb[j] + eye_rows[j]) for j in range(2)]
            o_a = [jax.nn.sigmoid(ab[j] + y) for j, y in enumerate((y0, y1, y2))]
            o_e_n, o_a_n, eye_d, joint_d, grasp, command = act(*k_act, o_e, o_a)
            w2, eaten, fallen, moved_eye, moved_hand = world_step(w, eye_d, joint_d, grasp, touch_r, snap, mouth)
            moved_eye, moved_hand = planned_moves(w, moved_eye, moved_hand, command)

            # P_t of each predictor from the pre-step sensors and the planned displacements (§2.3)
            args_p = event_args(sens, moved_eye, moved_hand)
            pb = c["pred_b"]
            zero4 = zf + jnp.zeros((4,), jnp.float32)
            dots = lax.cond(learns, lambda: predictor_sweep(args_p, zf), lambda: zero4)
            p_now = [jax.nn.sigmoid(pb[e] + lanes.lane(dots, e)) for e in range(n_ev)]

            sens2 = sensors(w2, fovea_r, touch_r, distractor)
            fw2 = flag_weights(sens2.touch, flag_rbf)
            x_eye2 = eye_features(sens2, fw2)
            cw2 = arm_copy_weights(sens2, fw2, clip)
            achieved = events(sens2)
            base = reward_eat * eaten.astype(jnp.float32) - grasp_cost * grasp.astype(jnp.float32)
            earned = [jnp.where(condition == d.EXTRINSIC, zf, jnp.maximum(0.0, a - jnp.where(condition == d.SUBTASKS, zf, p)))
                      for a, p in zip(achieved, p_now)]
            total = earned[0]
            for r in earned[1:]:
                total = total + r
            reward = base + total
            event_end = eaten | fallen
            done = event_end | (w2.steps >= wp.max_steps)
            need_extra = learns & done & ~event_end

            # the experts' TD updates (§1.2) with V_{t-1} from the old weights at x, V_t at x2
            (v_arm2,) = arm_products(w2.q0, w2.q1, sens2, cw2, (3,), zf)
            v_eye2 = lanes.lane_dot(indexing.take(ew, 2), x_eye2)
            not_end = (~event_end).astype(jnp.float32)
            d_eye = reward + gamma * (not_end * v_eye2) - eye_rows[2]
            d_arm = reward + gamma * (not_end * v_arm2) - v_arm
            g_eye = [(o_e_n[j] - o_e[j]) * o_e[j] * (1.0 - o_e[j]) for j in range(2)]
            g_arm = [(o_a_n[j] - o_a[j]) * o_a[j] * (1.0 - o_a[j]) for j in range(3)]
            row4 = lax.iota(jnp.int32, 4)[:, None]
            eye_coef = jnp.where(row4 == 0, lr_a * d_eye * g_eye[0],
                                 jnp.where(row4 == 1, lr_a * d_eye * g_eye[1],
                                           jnp.where(row4 == 2, lr_c * d_eye, 0.0)))
            ew_new = ew + eye_coef * x_eye[None, :]
            eb_new = tuple(jnp.where(actor_bias, eb[j] + lr_a * d_eye * g_eye[j], eb[j]) for j in range(2))  # §1.2
            arm_coef = [lr_a * d_arm * g for g in g_arm] + [lr_c * d_arm]
            ab_new = tuple(jnp.where(actor_bias, ab[j] + lr_a * d_arm * g_arm[j], ab[j]) for j in range(3))
            arm_products(w.q0, w.q1, sens, cw, (0, 1, 2, 3), zf, coef=arm_coef)

            # the evaluation-only extra step (§2.3): P_{t+1} where an intrinsic trial times out, from the
            # updated experts (its arm products read the arm's new weights; elsewhere its result is unused)
            y_extra = lax.cond(need_extra, lambda: arm_products(w2.q0, w2.q1, sens2, cw2, (0, 1, 2), zf),
                               lambda: [zf] * 3)
            ew_e = [lanes.lane_dot(indexing.take(ew_new, j), x_eye2) for j in range(2)]
            o_e_x = [jax.nn.sigmoid(eb_new[j] + ew_e[j]) for j in range(2)]
            o_a_x = [jax.nn.sigmoid(ab_new[j] + y_extra[j]) for j in range(3)]
            _, _, eye_dx, joint_dx, grasp_x, command_x = act(*k_eval, o_e_x, o_a_x)
            _, _, _, moved_eye_x, moved_hand_x = world_step(w2, eye_dx, joint_dx, grasp_x, touch_r, snap, mouth)
            moved_eye_x, moved_hand_x = planned_moves(w2, moved_eye_x, moved_hand_x, command_x)
            args_x = event_args(sens2, moved_eye_x, moved_hand_x)

            # the predictors' updates (§2.3): the previous step's δ = A_t + γ_p P_t − P_{t−1} with a_{t−1}, then at a
            # trial's end δ = A_{t+1} + γ_p P_{t+1} − P_t with a_t (P_{t+1} = 0 at a world event)
            a_now = events(sens)
            pend = c["pending"]
            valid = c["valid"] > 0
            coefs = []
            for e in range(n_ev):
                p_prev = lanes.lane(pend, 5 * e + 4)
                coefs.append(jnp.where(valid & live[e], p_lr * (a_now[e] + p_gamma * p_now[e] - p_prev), 0.0))
            coef_prev = lanes.vector(*coefs, *([zf] * (4 - n_ev)))
            args_prev = tuple(((lanes.lane(pend, 5 * e), lanes.lane(pend, 5 * e + 1)),
                               (lanes.lane(pend, 5 * e + 2), lanes.lane(pend, 5 * e + 3))) for e in range(n_ev))
            lax.cond(learns & valid, lambda: predictor_sweep(args_prev, zf, coef_prev), lambda: zero4)
            extra_dots = lax.cond(need_extra, lambda: predictor_sweep(args_x, zf), lambda: zero4)
            new_pb = [jnp.where(learns & pred_bias, pb[e] + coefs[e], pb[e]) for e in range(n_ev)]  # §2.3
            p_extra = [jax.nn.sigmoid(new_pb[e] + lanes.lane(extra_dots, e)) for e in range(n_ev)]
            coef_end = [jnp.where(live[e], p_lr * (achieved[e] + p_gamma * (not_end * p_extra[e]) - p_now[e]), 0.0)
                        for e in range(n_ev)]
            lax.cond(learns & done, lambda: predictor_sweep(args_p, zf, lanes.vector(*coef_end, *([zf] * (4 - n_ev)))),
                     lambda: zero4)
            new_pb = [jnp.where(learns & done & pred_bias, new_pb[e] + coef_end[e], new_pb[e]) for e in range(n_ev)]

            pending = _pending_vector(args_p, p_now)
            block_f = c["block_f"] + lanes.vector(*earned, *([jnp.float32(0.0)] * (4 - n_ev)))
            fresh = lax.cond(done, lambda: reset(*k_reset, touch_r, fovea_r, zf), lambda: w2)
            return dict(world=fresh, k1=k_next[0], k2=k_next[1], eye_w=ew_new, eye_b=eb_new, arm_b=ab_new,
                        pred_b=tuple(new_pb), pending=pending,
                        valid=(~done).astype(jnp.int32), trials_done=c["trials_done"] + done.astype(jnp.int32),
                        block_eaten=c["block_eaten"] + eaten.astype(jnp.int32), block_steps=c["block_steps"] + 1,
                        block_f=block_f)

        def init():
            wf, it, bias = ins.world_f, ins.ints, ins.bias
            world = _World(wf[0], wf[1], wf[2], wf[3], wf[4], wf[5], wf[6], wf[7], it[0] > 0, it[1])
            return dict(world=world, k1=ins.key[0], k2=ins.key[1], eye_w=ins.eye_w[...],
                        eye_b=(bias[0], bias[1]), arm_b=(bias[2], bias[3], bias[4]),
                        pred_b=tuple(bias[5 + e] for e in range(n_ev)),
                        pending=ins.pending[...], valid=it[4], trials_done=it[5], block_eaten=it[6],
                        block_steps=it[7], block_f=ins.block_f[...])

        def finish(c):
            w = c["world"]
            outs.world_f[...] = lanes.vector(w.q0, w.q1, w.e0, w.e1, w.f0, w.f1, w.g0, w.g1)
            zi = jnp.zeros((), jnp.int32)
            outs.ints[...] = lanes.vector(w.held.astype(jnp.int32), w.steps, zi, zi, c["valid"], c["trials_done"],
                                          c["block_eaten"], c["block_steps"])
            outs.eye_w[...] = c["eye_w"]
            eb, ab, pb = c["eye_b"], c["arm_b"], c["pred_b"]
            z = jnp.float32(0.0)
            outs.bias[...] = lanes.vector(eb[0], eb[1], ab[0], ab[1], ab[2], *(pb[e] for e in range(n_ev)),
                                          *([z] * (3 - n_ev)))
            outs.pending[...] = c["pending"]
            outs.block_f[...] = c["block_f"]
            outs.key[...] = lanes.vector(c["k1"], c["k2"])

        finish(lax.while_loop(lambda c: c["trials_done"] < trials_per_segment, step, init()))

    return kernel


def _grid_inputs(args):
    """The event grids' inputs, one lane per (predictor e, grid g) at 2e + g: ([8] offsets, [8] planned
    displacements) from args' ((offset x, y), (planned x, y)) per predictor (grid 0 pairs the x's, 1 the y's)."""
    offsets = [o[g] for o, _ in args for g in range(2)]
    planned = [p[g] for _, p in args for g in range(2)]
    pad = [offsets[0] * 0.0] * (8 - len(offsets))
    return lanes.vector(*offsets, *pad), lanes.vector(*planned, *pad)


def _pending_vector(args_p, p_now):
    """Pending's numbers (offset x, y, planned x, y, P per predictor) as the [16] lanes of KernelState.pending."""
    values = [v for (o, p), pn in zip(args_p, p_now) for v in (*o, *p, pn)]
    return lanes.vector(*values, *([jnp.float32(0.0)] * (N_PENDING - len(values))))


def segment_call(spec: d.DopamineSpec, trials_per_segment: int, interpret: bool = False,
                 layout: KernelLayout | None = None):
    """(KernelState, KernelParams) -> KernelState after the segment's training (one pallas_call; layout:
    default LAYOUT)."""
    layout = (LAYOUT if layout is None else layout).checked()
    row_chunk = layout.row_chunk
    kernel = make_kernel(spec, trials_per_segment, row_chunk)
    views = {"arm_w": (ARM_OUTPUTS, 2, TILE // row_chunk, row_chunk, TILE),
             "pred_w": (N_SLOTS, 2, TILE // row_chunk, row_chunk, TILE)}

    def block(a):
        return pl.BlockSpec((None, *a.shape[1:]), lambda i: (i,) + (0,) * (a.ndim - 1))

    def call(ks: KernelState, kp: KernelParams) -> KernelState:
        b = ks.key.shape[0]
        ks_in = [a.reshape(b, *views[f]) if f in views else a for f, a in zip(ks._fields, ks)]
        out = pl.pallas_call(
            kernel, grid=(b,), in_specs=[block(a) for a in (*ks_in, *kp)], out_specs=[block(a) for a in ks_in],
            out_shape=[jax.ShapeDtypeStruct(a.shape, a.dtype) for a in ks_in],
            input_output_aliases={i: i for i in range(len(ks_in))}, interpret=interpret,
            compiler_params=pltriton.CompilerParams(num_warps=layout.num_warps))(*ks_in, *kp)
        return KernelState(*(o.reshape(a.shape) for o, a in zip(out, ks)))

    return call


def shared_spec(systems) -> d.DopamineSpec:
    """The spec the groups' kernel is built for: the systems' own, which may differ only in the distractor
    (a replication's number in the kernel); otherwise a ValueError naming the difference."""
    specs = {dataclasses.replace(s.spec, world=dataclasses.replace(s.spec.world, distractor=False)) for s in systems}
    if len(specs) != 1:
        raise ValueError(f"the chapter-3 kernel runs groups whose specs differ only in the distractor, got {specs}")
    return specs.pop()


def train_groups(systems: dict, states: dict, params: dict, trials_per_segment: int, interpret: bool | None = None,
                 layout: KernelLayout | None = None) -> dict:
    """Every group's training segment in one launch (both set-ups' replications side by side: one wave of
    programs instead of one per group); the reference: train_until_done over DopamineSystem.train_step."""
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    groups = list(states)
    parts = [to_kernel(systems[g], states[g], params[g]) for g in groups]
    ks = KernelState(*(jnp.concatenate(x) for x in zip(*(k for k, _ in parts))))
    kp = KernelParams(*(jnp.concatenate(x) for x in zip(*(p for _, p in parts))))
    ks = segment_call(shared_spec([systems[g] for g in groups]), trials_per_segment, interpret, layout)(ks, kp)
    out, start = {}, 0
    for g in groups:
        n = states[g].trials_done.shape[0]
        out[g] = from_kernel(systems[g], KernelState(*(a[start:start + n] for a in ks)), states[g])
        start += n
    return out


def train_segment(system: d.DopamineSystem, states: d.DopamineState, params: d.DopamineParams,
                  trials_per_segment: int, interpret: bool | None = None,
                  layout: KernelLayout | None = None) -> d.DopamineState:
    """One group's training segment (train_groups of that group alone)."""
    return train_groups({"g": system}, {"g": states}, {"g": params}, trials_per_segment, interpret, layout)["g"]

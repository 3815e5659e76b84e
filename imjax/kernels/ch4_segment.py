"""The chapter-4 training segment as one Pallas kernel: one program per replication runs its own
while_loop over arm steps until it has done the segment's trials (models.md §3, §1.2-1.4;
docs/fused_segment_kernel.md).

The step is the reference's (`CoupledArmSystem.train_step`) written in padded per-lane form
(`imjax.kernels.lanes`): state features on 128 lanes, the 8 experts, the PEI history and the trial
record in registers, the predictor weights W in global memory, each row a tile (1 × 128 lanes, or
128 × 32 for the state-action grid's two factors: `weight_tile`), one or two rows read and written
per step. Random numbers are the reference's stream (`imjax.kernels.threefry`), so a kernel
trajectory equals the reference's until float rounding (exp, the order of sums) tips a discrete event.

`train_segment(system, states, inputs, trials)` converts a group's batched `ReplicationState` to the
kernel's padded arrays, runs the kernel (interpret mode on a CPU) and converts back.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.core import actor_critic, indexing, rbf, selector, signals
from imjax.engine.segment import pad_rows
from imjax.envs import arm2d
from imjax.kernels import lanes, threefry
from imjax.systems.coupled_arm import (
    SIGNAL_PE,
    SIGNAL_PEI,
    SIGNAL_RND,
    SIGNAL_TD,
    STEP_NOISE,
    STEP_TRIAL,
    TRIAL_START,
    TRIAL_TASK,
    CoupledArmSystem,
)
from imjax.systems.predictor_families import KIND_KB, KIND_SAP, KIND_SP, KIND_TP, PredictorTrial

FEATURE_LANES = 128  # the 10×10 state grid
TRIAL_SLOTS = 32  # steps of a trial kept for the predictors (max_steps ≤ 32)
HISTORY_LANES = 128  # the PEI ring of 2T attempts (2T ≤ 128)
N_FLOAT_PARAMS, N_INT_PARAMS, N_TRIAL = 16, 8, 8
ACTION_LANES = 32  # the 5×5 command factor of the state-action grid


class KernelLayout(NamedTuple):
    """How one group's kernel maps onto the GPU. Speed only: every layout gives the same arrays (tested).

    num_warps: warps per program; row_chunk: lanes of a W row handled at once (fewer registers per
    program); experts_in_memory: expert k's rows read and written in global memory each step instead of
    all 8 experts in registers; reps_per_program: replications stepped by one program, in lock-step
    (a power of two; > 1 keeps the experts in memory); history_in_memory: expert k's row of PEI errors
    read and written in global memory each step instead of all 8 rows in registers.
    """

    num_warps: int
    row_chunk: int = 4096
    experts_in_memory: bool = False
    reps_per_program: int = 1
    history_in_memory: bool = False

    @classmethod
    def parse(cls, text: str) -> KernelLayout:
        """'WARPS[,CHUNK[,MEMORY[,REPS[,HISTORY]]]]' (MEMORY, HISTORY 0 or 1: experts_in_memory,
        history_in_memory), e.g. '2,512,1'."""
        try:
            values = [int(v) for v in text.split(",")]
            if not 1 <= len(values) <= 5 or any(values[j] not in (0, 1) for j in _FLAG_FIELDS if j < len(values)):
                raise ValueError
        except ValueError:
            raise ValueError(f"kernel layout {text!r}: expected WARPS[,CHUNK[,MEMORY 0|1[,REPS[,HISTORY 0|1]]]]") \
                from None
        fields = [bool(v) if j in _FLAG_FIELDS else v for j, v in enumerate(values)]
        return cls(*fields).checked(f"kernel layout {text!r}: ")

    def checked(self, context: str = "") -> KernelLayout:
        """self, if its warps and replications per program are powers of two; else a ValueError naming them."""
        for name in ("num_warps", "reps_per_program"):
            v = getattr(self, name)
            if v < 1 or v & (v - 1):
                raise ValueError(f"{context}{name} = {v} must be a power of two")
        return self

    def text(self) -> str:
        return (f"{self.num_warps},{self.row_chunk},{int(self.experts_in_memory)},{self.reps_per_program},"
                f"{int(self.history_in_memory)}")


_FLAG_FIELDS = (2, 4)  # KernelLayout's fields written 0|1 in its text: experts_in_memory, history_in_memory

# the layout of each width group's kernel: the fastest measured at the sweep's 2,520 replications (H100 and
# H200, docs/bench/history.md): one warp per program, the experts and the PEI history in memory, so that an SM
# holds more programs at once (narrow: all 1,440 in one wave)
LAYOUT = {"narrow": KernelLayout(1, 4096, True, history_in_memory=True),
          "wide": KernelLayout(1, 256, True, history_in_memory=True)}
LAYOUT_ENV = "IMJAX_CH4_KERNEL_LAYOUT"


def parse_layouts(text: str) -> dict[str, KernelLayout]:
    """'narrow=WARPS,...;wide=WARPS,...' (either part may be left out) -> {group: layout}."""
    layouts = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        group, _, value = part.partition("=")
        if group.strip() not in LAYOUT:
            raise ValueError(f"kernel layout {part!r}: the group must be one of {sorted(LAYOUT)} (GROUP=WARPS,...)")
        layouts[group.strip()] = KernelLayout.parse(value.strip())
    return layouts


def layout_of(system: CoupledArmSystem) -> KernelLayout:
    """The layout in force for a group of this system (by predictor width)."""
    return LAYOUT["wide" if system.predictors.wide else "narrow"]


def layouts_text() -> str:
    """LAYOUT in parse_layouts' form (recorded with benchmarks)."""
    return ";".join(f"{g}={layout.text()}" for g, layout in LAYOUT.items())


if os.environ.get(LAYOUT_ENV):  # a layout chosen without editing the code (scripts/device/gpu_session.sh)
    try:
        LAYOUT.update(parse_layouts(os.environ[LAYOUT_ENV]))
    except ValueError as e:
        raise ValueError(f"{LAYOUT_ENV}: {e}") from None


def check_supported(system: CoupledArmSystem) -> None:
    """The kernel's static limits (powers of two for Triton); a clear error otherwise."""
    problems = unsupported(system)
    if problems:
        raise ValueError("engine.step_kernel = 'pallas' does not support: " + "; ".join(problems))


def unsupported(system: CoupledArmSystem) -> list[str]:
    """What in this system the kernel cannot run (empty: supported)."""
    s = system.spec
    problems = []
    if s.n_tasks != 8:
        problems.append(f"n_tasks = {s.n_tasks} (the kernel is written for 8)")
    if s.max_steps > TRIAL_SLOTS:
        problems.append(f"max_steps = {s.max_steps} > {TRIAL_SLOTS}")
    if 2 * s.pei_window > HISTORY_LANES:
        problems.append(f"pei_window = {s.pei_window} > {HISTORY_LANES // 2}")
    if s.start_candidates != 16:
        problems.append(f"start_candidates = {s.start_candidates} (the kernel draws 16)")
    if s.state_grid.n_units > FEATURE_LANES:
        problems.append(f"state grid of {s.state_grid.n_units} units > {FEATURE_LANES}")
    if system.predictors.wide:
        grid = s.state_action_grid
        if grid.ndim != 4:
            problems.append(f"a {grid.ndim}-D state-action grid (the kernel factors a 4-D one as 2 + 2)")
        else:
            units = [g.n_units for g in _split_grid(grid, 2)]
            if units[0] > FEATURE_LANES or units[1] > ACTION_LANES:
                problems.append(f"state-action grid factors of {units[0]} × {units[1]} units "
                                f"> {FEATURE_LANES} × {ACTION_LANES}")
    return problems


def weight_tile(system: CoupledArmSystem) -> tuple[int, int]:
    """(R, C): each W row is an R × C tile in the kernel. Narrow groups (TP, SP): 1 × 128 lanes. With
    the state-action grid (SAP, KB) its factors are the tile's axes, 128 (10 × 10 state units) × 32
    (5 × 5 command units), so a row's activations are one outer product of two small activation
    vectors (§1.1: the Gaussian of the 4-D input factorises); SP and TP rows of a wide group use
    column 0."""
    return (FEATURE_LANES, ACTION_LANES) if system.predictors.wide else (1, FEATURE_LANES)


def _split_grid(grid: rbf.RBFGrid, ndim: int) -> tuple[rbf.RBFGrid, rbf.RBFGrid]:
    """The grid's first ndim dimensions and the rest, as two grids (their units' product is the grid)."""
    return (rbf.RBFGrid(grid.lo[:ndim], grid.hi[:ndim], grid.sizes[:ndim]),
            rbf.RBFGrid(grid.lo[ndim:], grid.hi[ndim:], grid.sizes[ndim:]))


def _weights_to_tiles(system: CoupledArmSystem, w, kind):
    """W [B, n_tasks, width] (reference layout) -> [B, n_tasks · R, C] (kernel tiles)."""
    b, n, width = w.shape
    r, c = weight_tile(system)
    if not system.predictors.wide:
        return lanes.pad_last(w, c)
    ns, na = (g.n_units for g in _split_grid(system.spec.state_action_grid, 2))
    sa = jnp.pad(w.reshape(b, n, ns, na), ((0, 0), (0, 0), (0, r - ns), (0, c - na)))
    first = min(width, system.spec.state_grid.n_units)  # SP's units (TP: unit 0) in column 0
    col0 = jnp.pad(w[..., :first, None], ((0, 0), (0, 0), (0, r - first), (0, c - 1)))
    is_sa = ((kind == KIND_SAP) | (kind == KIND_KB))[:, None, None, None]
    return jnp.where(is_sa, sa, col0).reshape(b, n * r, c)


def _weights_from_tiles(system: CoupledArmSystem, tiles, kind, width: int):
    """The inverse of _weights_to_tiles -> [B, n_tasks, width]."""
    r, c = weight_tile(system)
    b, n = tiles.shape[0], tiles.shape[1] // r
    if not system.predictors.wide:
        return tiles[..., :width]
    ns, na = (g.n_units for g in _split_grid(system.spec.state_action_grid, 2))
    t = tiles.reshape(b, n, r, c)
    first = min(width, system.spec.state_grid.n_units)
    col0 = lanes.pad_last(t[:, :, :first, 0], width)
    is_sa = ((kind == KIND_SAP) | (kind == KIND_KB))[:, None, None]
    return jnp.where(is_sa, t[:, :, :ns, :na].reshape(b, n, ns * na), col0)


class KernelState(NamedTuple):
    """A group's replication state as padded [B, n] arrays (the kernel's in/out buffers)."""

    actor_w: jnp.ndarray  # [B, 8 * 2 * 128] (task, output, lane)
    actor_b: jnp.ndarray  # [B, 16] (task, output)
    critic_w: jnp.ndarray  # [B, 8 * 128]
    weights: jnp.ndarray  # [B, 8 · R, C] predictor W, one R × C tile per row (weight_tile)
    history: jnp.ndarray  # [B, 8 * 128] PEI errors
    history_count: jnp.ndarray  # [B, 8] int32
    selector_q: jnp.ndarray  # [B, 8]
    trial_f: jnp.ndarray  # [B, 8]: α, β, td_sum, p_prev, p_last, p_start, kb_error_sum, 0
    trial_i: jnp.ndarray  # [B, 8] int32: task, t, predictor steps, trials_done, block steps, 0, 0, 0
    key: jnp.ndarray  # [B, 2] uint32
    inputs: jnp.ndarray  # [B, 4 * 32] predictor inputs (α, β, Δα, Δβ) by (dimension, slot)
    preds: jnp.ndarray  # [B, 32]
    selections: jnp.ndarray  # [B, 8] int32
    successes: jnp.ndarray  # [B, 8] int32
    signal_sum: jnp.ndarray  # [B, 8]
    prediction_sum: jnp.ndarray  # [B, 8]


class KernelParams(NamedTuple):
    floats: jnp.ndarray  # [B, 16]: γ, η_c, η_a, noise, τ, α, η_p, γ_p, radius, 0...
    ints: jnp.ndarray  # [B, 8] int32: signal, PEI mode, predictor kind, TD rule, 0...
    cx: jnp.ndarray  # [B, 8] object centres
    cy: jnp.ndarray  # [B, 8]






def to_kernel(system: CoupledArmSystem, st, inputs) -> tuple[KernelState, KernelParams]:
    """Batched ReplicationState + GroupInputs -> the kernel's padded arrays."""
    b = st.trials_done.shape[0]
    e, tr, pt = st.experts, st.trial, st.trial.pred
    f32 = jnp.float32
    state = KernelState(
        actor_w=lanes.pad_last(e.actor_w, FEATURE_LANES).reshape(b, -1), actor_b=e.actor_b.reshape(b, -1),
        critic_w=lanes.pad_last(e.critic_w, FEATURE_LANES).reshape(b, -1),
        weights=_weights_to_tiles(system, st.predictor, inputs.params.predictor.kind),
        history=lanes.pad_last(st.history.errors, HISTORY_LANES).reshape(b, -1), history_count=st.history.count,
        selector_q=st.selector_q,
        trial_f=lanes.columns(tr.q[:, 0], tr.q[:, 1], tr.td_sum, pt.p_prev, pt.p_last, pt.p_start, pt.kb_error_sum, n=N_TRIAL),
        trial_i=lanes.columns(tr.task, tr.t, pt.steps, st.trials_done, st.block.steps, n=N_TRIAL),
        key=st.key, inputs=lanes.pad_last(jnp.swapaxes(pt.inputs, 1, 2), TRIAL_SLOTS).reshape(b, -1),
        preds=lanes.pad_last(pt.preds, TRIAL_SLOTS), selections=st.block.selections, successes=st.block.successes,
        signal_sum=st.block.signal_sum, prediction_sum=st.block.prediction_sum)
    p = inputs.params
    bc = lambda x: jnp.broadcast_to(jnp.asarray(x, f32), (b,))  # noqa: E731
    params = KernelParams(
        floats=lanes.columns(*(bc(x) for x in (p.expert.gamma, p.expert.lr_critic, p.expert.lr_actor, p.noise, p.tau, p.alpha,
                                          p.predictor.lr, p.predictor.gamma, inputs.layout.radius)), n=N_FLOAT_PARAMS),
        ints=lanes.columns(p.signal, p.pei_mode, p.predictor.kind, p.predictor.td_rule.astype(jnp.int32),
                           jnp.broadcast_to(p.expert.learn_bias, p.signal.shape).astype(jnp.int32), n=N_INT_PARAMS),
        cx=inputs.layout.centres[..., 0], cy=inputs.layout.centres[..., 1])
    return state, params


def from_kernel(system: CoupledArmSystem, ks: KernelState, st, kind):
    """The kernel's arrays -> the batched ReplicationState (st gives the shapes and test keys; kind [B]
    the predictor kinds)."""
    s = system.spec
    b, n, t = st.trials_done.shape[0], s.n_tasks, s.max_steps
    nf, width, hist = s.state_grid.n_units, st.predictor.shape[-1], st.history.errors.shape[-1]
    experts = actor_critic.ExpertState(ks.actor_w.reshape(b, n, 2, FEATURE_LANES)[..., :nf], ks.actor_b.reshape(b, n, 2),
                                       ks.critic_w.reshape(b, n, FEATURE_LANES)[..., :nf])
    f, i = ks.trial_f, ks.trial_i
    pred = PredictorTrial(inputs=jnp.swapaxes(ks.inputs.reshape(b, 4, TRIAL_SLOTS)[..., :t], 1, 2),
                          preds=ks.preds[:, :t], steps=i[:, 2], p_prev=f[:, 3], p_last=f[:, 4], p_start=f[:, 5],
                          kb_error_sum=f[:, 6])
    trial = st.trial._replace(q=f[:, :2], task=i[:, 0], t=i[:, 1], td_sum=f[:, 2], pred=pred)
    block = st.block._replace(selections=ks.selections, successes=ks.successes, signal_sum=ks.signal_sum,
                              prediction_sum=ks.prediction_sum, steps=i[:, 4])
    return st._replace(
        key=ks.key, experts=experts, selector_q=ks.selector_q,
        predictor=_weights_from_tiles(system, ks.weights, kind, width),
        history=signals.ErrorHistory(ks.history.reshape(b, n, HISTORY_LANES)[..., :hist], ks.history_count),
        trial=trial, trials_done=i[:, 3], block=block)










class _Carry(NamedTuple):
    aw: jnp.ndarray  # [8, 2, 128]
    ab: jnp.ndarray  # [8, 2]
    cw: jnp.ndarray  # [8, 128]
    he: jnp.ndarray  # [8, 128]
    hc: jnp.ndarray  # [8]
    sq: jnp.ndarray  # [8]
    q0: jnp.ndarray
    q1: jnp.ndarray
    td_sum: jnp.ndarray
    p_prev: jnp.ndarray
    p_last: jnp.ndarray
    p_start: jnp.ndarray
    kb_sum: jnp.ndarray
    task: jnp.ndarray
    t: jnp.ndarray
    p_steps: jnp.ndarray
    done_trials: jnp.ndarray
    b_steps: jnp.ndarray
    k1: jnp.ndarray
    k2: jnp.ndarray
    inp: jnp.ndarray  # [4, 32]
    prd: jnp.ndarray  # [32]
    feat: jnp.ndarray  # [128] state features of (q0, q1): the last step's next-state features
    x_prev: tuple  # the previous step's predictor input (α, β, Δα, Δβ) as scalars (TD rule)
    centre: tuple  # the current task's object centre (x, y)
    bs: jnp.ndarray  # [8]
    bk: jnp.ndarray
    bg: jnp.ndarray
    bp: jnp.ndarray


def chunk_rows(system: CoupledArmSystem, chunk: int) -> int:
    """Tile rows of W handled at once for a chunk of `chunk` lanes (KernelLayout.row_chunk)."""
    tile_r, tile_c = weight_tile(system)
    chunk = min(tile_r * tile_c, chunk)
    rows = max(1, chunk // tile_c)
    if rows & (rows - 1) or rows > tile_r:
        raise ValueError(f"row chunk {chunk}: {rows} tile rows must be a power of two <= {tile_r}")
    return rows


def make_kernel(system: CoupledArmSystem, trials_per_segment: int, layout: KernelLayout):
    """The kernel body for one program (refs: KernelState, KernelParams, then KernelState out)."""
    s = system.spec
    fam = system.predictors
    kinds = set(fam.kinds)
    n_state = len(KernelState._fields)
    ring = 2 * s.pei_window

    # W rows (R × C tiles) are processed in chunks of `rows` tile rows (fewer registers per program);
    # tile rows past the last unit are skipped
    tile_r, tile_c = weight_tile(system)
    rows = chunk_rows(system, layout.row_chunk)
    reps_per_program = layout.reps_per_program
    # 8 experts × R do not fit in registers
    experts_in_memory = layout.experts_in_memory or reps_per_program > 1
    history_in_memory = layout.history_in_memory
    used_rows = 1
    if fam.wide:
        sa_state, sa_command = _split_grid(s.state_action_grid, 2)
        used_rows = max(sa_state.n_units, s.state_grid.n_units if "sp" in kinds else 1)
    n_chunks = -(-used_rows // rows)

    # the state-action grid's state factor is the state grid itself: its features are reused
    reuse_state = fam.wide and rows == FEATURE_LANES and sa_state == s.state_grid

    def predictor_features(kind, x0, x1, x2, x3, offset=0, state_feat=None):
        """TaskPredictors.features as the [rows, C] chunk of tile rows [offset, offset + rows)."""
        row = lax.iota(jnp.int32, rows)[:, None] + offset
        col = lax.iota(jnp.int32, tile_c)[None, :]
        feat = jnp.zeros((rows, tile_c), jnp.float32)
        if not fam.wide:  # one row of C lanes
            if "tp" in kinds:
                feat = jnp.where(kind == KIND_TP, (col == 0).astype(jnp.float32), feat)
            if "sp" in kinds:
                feat = jnp.where(kind == KIND_SP, lanes.grid_features(s.state_grid, (x0, x1), tile_c)[None, :], feat)
            return feat
        first = (col == 0).astype(jnp.float32)
        if "tp" in kinds:
            feat = jnp.where(kind == KIND_TP, (row == 0).astype(jnp.float32) * first, feat)
        if "sp" in kinds:
            feat = jnp.where(kind == KIND_SP, lanes.grid_features(s.state_grid, (x0, x1), rows, offset)[:, None] * first,
                             feat)
        a_state = state_feat if state_feat is not None else lanes.grid_features(sa_state, (x0, x1), rows, offset)
        sa = (a_state[:, None]
              * lanes.grid_features(sa_command, (x2, x3), tile_c)[None, :])
        return jnp.where((kind == KIND_SAP) | (kind == KIND_KB), sa, feat)

    def over_chunks(body, init):
        """body(offset, carry) -> carry over the tile's row chunks (unrolled when there is one)."""
        if n_chunks == 1:
            return body(0, init)
        return lax.fori_loop(0, n_chunks, lambda i, c: body(i * rows, c), init)

    def running(c):
        return c.done_trials < trials_per_segment

    def kernel(*refs):
        if reps_per_program == 1:
            init, step, finish = replication(*refs)
            finish(lax.while_loop(running, step, init()))
            return
        # R replications in lock-step: the loop runs while any has trials left; each step is vmapped over
        # the replications (refs batched on their first axis) and leaves a finished one as it was
        n = len(refs)

        def masked_step(*args):
            c = args[n]
            active = running(c)
            new = replication(*args[:n])[1](c, active)
            return jax.tree.map(lambda a, b_: jnp.where(active, a, b_), new, c)

        c0 = jax.vmap(lambda *r: replication(*r)[0]())(*refs)
        c = lax.while_loop(lambda c: jnp.max(running(c).astype(jnp.int32)) > 0,  # (no reduce_or in Triton)
                           lambda c: jax.vmap(masked_step)(*refs, c), c0)
        jax.vmap(lambda *args: replication(*args[:n])[2](args[n]))(*refs, c)

    def replication(*refs):
        """(init() -> carry, step(carry, active=None) -> carry, finish(carry)) of one replication's refs;
        active (R > 1): whether this replication still steps (its ref writes are kept only then)."""
        ins = KernelState(*refs[:n_state])
        par = KernelParams(*refs[n_state:n_state + 4])
        outs = KernelState(*refs[n_state + 4:])
        pf = [par.floats[j] for j in range(9)]
        gamma, lr_c, lr_a, noise, tau, alpha, p_lr, p_gamma, radius = pf
        sig, pei_mode, kind, td_rule, learn_bias = (par.ints[j] for j in range(5))
        cx, cy = par.cx[...], par.cy[...]
        expert_params = actor_critic.ExpertParams(gamma, lr_c, lr_a, learn_bias > 0)
        is_kb, is_tp = kind == KIND_KB, kind == KIND_TP
        stepwise = (kind == KIND_SP) | (kind == KIND_SAP)
        uses_td_rule = stepwise & (td_rule > 0)
        uses_delta_rule = stepwise & (td_rule == 0)
        w_ref = outs.weights  # aliased to ins.weights: rows read and written in place
        aw_ref, cw_ref = outs.actor_w, outs.critic_w  # (with experts_in_memory)
        he_ref = outs.history  # (with history_in_memory)
        placeholder = jnp.zeros((), jnp.float32)

        def step(c: _Carry, active=None) -> _Carry:
            idx = lanes.traced_index(c.t * 0)

            def keep(new, old):  # a ref write of a replication that has finished leaves the old value
                return new if active is None else jnp.where(active, new, old)

            (key1, key2), (s1, s2) = threefry.split2(c.k1, c.k2)
            u0 = threefry.uniform_at(s1, s2, jnp.uint32(STEP_NOISE))
            u1 = threefry.uniform_at(s1, s2, jnp.uint32(STEP_NOISE + 1))
            k = c.task
            m8 = lanes.row_mask(k, 8)

            # expert acts; the arm moves (§1.2, §3.1)
            feat = c.feat
            if experts_in_memory:  # expert k's rows from global memory (as whole [128] rows, see KernelState)
                out_row = lax.iota(jnp.int32, 2)[:, None]
                actor_w = jnp.where(out_row == 0, aw_ref[k, idx(0)][None, :], aw_ref[k, idx(1)][None, :])
                critic_w = cw_ref[k]
            else:
                actor_w, critic_w = jnp.sum(m8[:, None, None] * c.aw, axis=0), jnp.sum(m8[:, None] * c.cw, axis=0)
            expert = actor_critic.ExpertState(actor_w, jnp.sum(m8[:, None] * c.ab, axis=0), critic_w)
            o = lanes.actor_output(expert, feat)
            o_noisy = actor_critic.noisy_command(o, noise * (2.0 * lanes.vector(u0, u1) - 1.0))
            dq = arm2d.command_to_delta(o_noisy, s.max_delta)
            dq0, dq1 = lanes.lane(dq, 0), lanes.lane(dq, 1)
            qn0 = jnp.clip(c.q0 + dq0, arm2d.JOINT_LO, arm2d.JOINT_HI)
            qn1 = jnp.clip(c.q1 + dq1, arm2d.JOINT_LO, arm2d.JOINT_HI)
            reached = lanes.hand_touches(qn0, qn1, *c.centre, radius)
            t = c.t + 1
            timeout = (~reached) & (t >= s.max_steps)
            done = reached | timeout
            outcome = reached.astype(jnp.float32)

            feat_next = lanes.grid_features(s.state_grid, (qn0, qn1), FEATURE_LANES)
            delta = actor_critic.td_error(outcome, lanes.value(expert, feat), lanes.value(expert, feat_next), reached, gamma)
            new = actor_critic.update(expert, feat, o, o_noisy, delta, expert_params, 1.0)
            ab = c.ab * (1.0 - m8[:, None]) + m8[:, None] * new.actor_b[None]
            if experts_in_memory:
                aw, cw = c.aw, c.cw
                out_row = lax.iota(jnp.int32, 2)[:, None]
                for j in range(2):
                    aw_ref[k, idx(j)] = keep(jnp.sum(jnp.where(out_row == j, new.actor_w, 0.0), axis=0),
                                                jnp.sum(jnp.where(out_row == j, actor_w, 0.0), axis=0))
                cw_ref[k] = keep(new.critic_w, critic_w)
            else:
                aw = c.aw * (1.0 - m8[:, None, None]) + m8[:, None, None] * new.actor_w[None]
                cw = c.cw * (1.0 - m8[:, None]) + m8[:, None] * new.critic_w[None]

            # predictor (TaskPredictors.step): rows r0, r1 of W, read for the outputs, then updated
            x_cur = (c.q0, c.q1, dq0, dq1)
            r0, r1 = jnp.where(is_kb, 0, k), jnp.where(is_kb, 1, k)

            single = (predictor_features(kind, *x_cur, state_feat=feat if reuse_state else None)
                      if n_chunks == 1 else None)  # computed once

            def features_now(off):
                return single if single is not None else predictor_features(kind, *x_cur, offset=off)

            def dots(off, acc):  # per-lane partial sums over the chunks, reduced once after them
                fp = features_now(off)
                i = idx(off // rows)
                return acc[0] + w_ref[r0, i] * fp, acc[1] + w_ref[r1, i] * fp

            zero_chunk = jnp.zeros((rows, tile_c), jnp.float32)
            y0, y1 = (jnp.sum(a) for a in over_chunks(dots, (zero_chunk, zero_chunk)))
            ends = done.astype(jnp.float32)
            pred = jax.nn.sigmoid(y0)
            slot = lax.iota(jnp.int32, TRIAL_SLOTS)
            x_new = lanes.vector(*x_cur)
            inp = jnp.where((slot == c.p_steps)[None, :], x_new[:, None], c.inp)
            prd = jnp.where(slot == c.p_steps, pred, c.prd)
            # predictors.predictor_td_error: δ_p = A + γ_p P_t - P_{t-1}, P_t = 0 when terminal (§1.4)
            delta_prev = jnp.where(c.p_steps > 0, p_gamma * pred - c.p_prev, 0.0)
            delta_end = ends * (outcome - pred)
            target0, target1 = qn0 / arm2d.JOINT_HI, qn1 / arm2d.JOINT_HI
            kb_error = (jnp.abs(y0 - target0) + jnp.abs(y1 - target1)) / 2.0

            def update(off, carry):
                feat_p = features_now(off)
                zero_row = jnp.zeros((rows, tile_c), jnp.float32)

                def td_row():
                    fp = predictor_features(kind, *c.x_prev, offset=off)
                    return delta_prev * fp + delta_end * feat_p

                def delta_rule_row():  # Σ_t (outcome - P_t) a_t over the trial (§1.4 [D])
                    def add(j, acc):
                        xj = jnp.sum(jnp.where((slot == j)[None, :], inp, 0.0), axis=1)
                        fj = predictor_features(kind, *(lanes.lane(xj, d) for d in range(4)), offset=off)
                        return acc + (outcome - lanes.lane(prd, j)) * fj
                    return lax.fori_loop(0, c.p_steps + 1, add, zero_row)

                row_td = lax.cond(uses_td_rule, td_row, lambda: zero_row)
                row_delta = lax.cond(uses_delta_rule & done, delta_rule_row, lambda: zero_row)
                stepwise_row = jnp.where(uses_td_rule, row_td, ends * row_delta)
                tp_row = ends * (outcome - y0) * feat_p
                first = jnp.where(is_tp, tp_row, jnp.where(stepwise, stepwise_row,
                                                           jnp.where(is_kb, (target0 - y0) * feat_p, zero_row)))
                w0 = w_ref[r0, idx(off // rows)]
                w1 = w_ref[r1, idx(off // rows)]
                w0_new = w0 + p_lr * first
                w_ref[r0, idx(off // rows)] = keep(w0_new, w0)
                w_ref[r1, idx(off // rows)] = keep(jnp.where(is_kb, w1 + p_lr * ((target1 - y1) * feat_p), w0_new), w1)
                return carry

            over_chunks(update, jnp.zeros((), jnp.int32))
            p_steps = c.p_steps + 1
            kb_sum = c.kb_sum + kb_error

            # end of trial: error, PE, logged prediction (TaskPredictors.trial_end), PEI history, signal, selector
            steps_f = jnp.maximum(p_steps, 1).astype(jnp.float32)
            used = slot < p_steps
            sw = (jnp.sum(jnp.where(used, jnp.abs(outcome - prd), 0.0)) / steps_f,
                  signals.competence_pe(reached, pred), jnp.sum(prd) / steps_f)
            tp = (jnp.abs(outcome - c.p_start), signals.competence_pe(reached, c.p_start), c.p_start)
            kb_mean = kb_sum / steps_f
            error, pe, prediction = (jnp.where(is_tp, a, jnp.where(stepwise, b_, jnp.where(is_kb, kb_mean, 0.0)))
                                     for a, b_ in zip(tp, sw))
            uses_history = (sig == SIGNAL_PE) | (sig == SIGNAL_PEI)
            if history_in_memory:  # expert k's row of errors from global memory
                he, row = c.he, he_ref[k]
                row_new, hc = lanes.history_push_row(row, c.hc, k, error, done & uses_history, ring)
                he_ref[k] = keep(row_new, row)
                pei = lanes.pei_row(row_new, indexing.take(hc, k), pei_mode, ring)
            else:
                he, hc = lanes.history_push(c.he, c.hc, k, error, done & uses_history, ring)
                pei = lanes.pei(he, hc, k, pei_mode, ring)
            td_sum = c.td_sum + delta
            signal = jnp.where(sig == SIGNAL_PEI, pei,
                               jnp.where(sig == SIGNAL_TD, td_sum / t.astype(jnp.float32),
                                         jnp.where(sig == SIGNAL_RND, 0.0, pe)))
            learns = (sig != SIGNAL_RND).astype(jnp.float32)
            sq = selector.update(c.sq, k, signal, alpha, ends * learns)
            one_k = (lax.iota(jnp.int32, 8) == k).astype(jnp.int32) * done.astype(jnp.int32)

            # the next trial (auto-reset) or the same one a step on
            def next_trial():
                """The next task and start (§1.3, §3.1 [D]) from the trial's uniforms (coupled_arm's slots), and
                W[task, 0] after this step's writes (TP's P of the next trial): only when a trial ends."""
                u2 = threefry.uniform_at(s1, s2, jnp.uint32(STEP_TRIAL + TRIAL_TASK))
                cand = STEP_TRIAL + TRIAL_START + 2 * lax.iota(jnp.uint32, 16)
                ua, ub = threefry.uniform_at(s1, s2, cand), threefry.uniform_at(s1, s2, cand + 1)
                task_new = selector.draw_from_uniform(u2, sq, tau, sig == SIGNAL_RND)
                centre = (lanes.lane(cx, task_new), lanes.lane(cy, task_new))
                qa, qb = lanes.start_from_uniform(ua, ub, *centre, radius)
                first_unit = (lax.iota(jnp.int32, rows)[:, None] == 0) & (lax.iota(jnp.int32, tile_c)[None, :] == 0)
                p0 = jnp.sum(jnp.where(first_unit, w_ref[task_new, idx(0)], 0.0))
                return task_new, qa, qb, p0, lanes.grid_features(s.state_grid, (qa, qb), FEATURE_LANES), centre

            def same_trial():
                return k, qn0, qn1, c.p_start, feat_next, c.centre

            if reps_per_program == 1:
                task_new, qa, qb, p_start_new, feat_new, centre = lax.cond(done, next_trial, same_trial)
            else:  # vmap does not take a cond that reads refs: both, then a select
                task_new, qa, qb, p_start_new, feat_new, centre = jax.tree.map(
                    lambda a, b_: jnp.where(done, a, b_), next_trial(), same_trial())
            z = jnp.zeros((), jnp.float32)
            pick = lambda a, b_: jnp.where(done, a, b_)  # noqa: E731
            return _Carry(
                aw=aw, ab=ab, cw=cw, he=he, hc=hc, sq=sq, q0=qa, q1=qb, td_sum=pick(z, td_sum),
                p_prev=pick(z, pred), p_last=pick(z, pred), p_start=p_start_new, kb_sum=pick(z, kb_sum),
                task=task_new, t=pick(0, t), p_steps=pick(0, p_steps),
                done_trials=c.done_trials + done.astype(jnp.int32), b_steps=c.b_steps + 1, k1=key1, k2=key2,
                inp=jnp.where(done, 0.0, inp), prd=jnp.where(done, 0.0, prd), feat=feat_new, x_prev=x_cur,
                centre=centre, bs=c.bs + one_k,
                bk=c.bk + one_k * reached.astype(jnp.int32), bg=c.bg + one_k.astype(jnp.float32) * signal,
                bp=c.bp + one_k.astype(jnp.float32) * prediction)

        def init() -> _Carry:
            tf, ti = ins.trial_f, ins.trial_i
            inp0 = ins.inputs[...].reshape(4, TRIAL_SLOTS)
            last = (lax.iota(jnp.int32, TRIAL_SLOTS) == jnp.maximum(ti[2] - 1, 0))[None, :]
            x_last = jnp.sum(jnp.where(last, inp0, 0.0), axis=1)
            return _Carry(
                aw=placeholder if experts_in_memory else ins.actor_w[...],
                ab=ins.actor_b[...].reshape(8, 2),
                cw=placeholder if experts_in_memory else ins.critic_w[...],
                he=placeholder if history_in_memory else ins.history[...],
                hc=ins.history_count[...], sq=ins.selector_q[...], q0=tf[0], q1=tf[1], td_sum=tf[2], p_prev=tf[3],
                p_last=tf[4], p_start=tf[5], kb_sum=tf[6], task=ti[0], t=ti[1], p_steps=ti[2], done_trials=ti[3],
                b_steps=ti[4], k1=ins.key[0], k2=ins.key[1], inp=ins.inputs[...].reshape(4, TRIAL_SLOTS),
                prd=ins.preds[...], feat=lanes.grid_features(s.state_grid, (tf[0], tf[1]), FEATURE_LANES),
                x_prev=tuple(lanes.lane(x_last, j) for j in range(4)), centre=(lanes.lane(cx, ti[0]), lanes.lane(cy, ti[0])),
                bs=ins.selections[...], bk=ins.successes[...], bg=ins.signal_sum[...],
                bp=ins.prediction_sum[...])

        def finish(c: _Carry):
            if not experts_in_memory:
                outs.actor_w[...] = c.aw
                outs.critic_w[...] = c.cw
            outs.actor_b[...] = c.ab.reshape(-1)
            if not history_in_memory:
                outs.history[...] = c.he
            outs.history_count[...] = c.hc
            outs.selector_q[...] = c.sq
            z = jnp.zeros((), jnp.float32)
            outs.trial_f[...] = lanes.vector(c.q0, c.q1, c.td_sum, c.p_prev, c.p_last, c.p_start, c.kb_sum, z)
            zi = jnp.zeros((), jnp.int32)
            outs.trial_i[...] = lanes.vector(c.task, c.t, c.p_steps, c.done_trials, c.b_steps, zi, zi, zi)
            outs.key[...] = lanes.vector(c.k1, c.k2)
            outs.inputs[...] = c.inp.reshape(-1)
            outs.preds[...] = c.prd
            outs.selections[...] = c.bs
            outs.successes[...] = c.bk
            outs.signal_sum[...] = c.bg
            outs.prediction_sum[...] = c.bp

        return init, step, finish

    return kernel


def segment_call(system: CoupledArmSystem, trials_per_segment: int, interpret: bool = False,
                 layout: KernelLayout | None = None):
    """(KernelState, KernelParams) -> KernelState after the segment's training (one pallas_call).

    layout: default layout_of(system). With reps_per_program > 1 the per-replication body is vmapped
    over a program's replications (they advance in lock-step, each frozen once done).
    """
    check_supported(system)
    layout = (layout_of(system) if layout is None else layout).checked()
    reps = layout.reps_per_program
    if reps > 1 and not interpret:  # measured with jax 0.11.2 on an H100 (docs/fused_segment_kernel.md)
        raise ValueError(f"reps_per_program = {reps} runs in interpret mode only: the GPU's Triton refuses the "
                         "vmapped lax.cond's integer select ('arith.select' operand #0 must be bool-like)")
    kernel = make_kernel(system, trials_per_segment, layout)
    n = system.spec.n_tasks
    tile_r, tile_c = weight_tile(system)
    rows = chunk_rows(system, layout.row_chunk)
    # the kernel's view of the arrays: expert and W rows addressed by integer indices (vmappable)
    views = {"actor_w": (n, 2, FEATURE_LANES), "critic_w": (n, FEATURE_LANES),
             "history": (n, HISTORY_LANES), "weights": (n, tile_r // rows, rows, tile_c)}

    def spec(a):  # a program's replications (one: its first axis squeezed)
        return pl.BlockSpec((None if reps == 1 else reps, *a.shape[1:]), lambda i: (i,) + (0,) * (a.ndim - 1))

    def call(ks: KernelState, kp: KernelParams) -> KernelState:
        b = ks.key.shape[0]
        ks_in = pad_rows([a.reshape(b, *views[f]) if f in views else a for f, a in zip(ks._fields, ks)], b, reps)
        kp_in = pad_rows(list(kp), b, reps)  # rows padded to whole programs, dropped after
        out = pl.pallas_call(
            kernel, grid=(ks_in[0].shape[0] // reps,), in_specs=[spec(a) for a in (*ks_in, *kp_in)],
            out_specs=[spec(a) for a in ks_in], out_shape=[jax.ShapeDtypeStruct(a.shape, a.dtype) for a in ks_in],
            input_output_aliases={i: i for i in range(len(ks_in))}, interpret=interpret,
            compiler_params=pltriton.CompilerParams(num_warps=layout.num_warps))(*ks_in, *kp_in)
        return KernelState(*(o[:b].reshape(a.shape) for o, a in zip(out, ks)))

    return call


def train_segment(system: CoupledArmSystem, states, inputs, trials_per_segment: int, interpret: bool | None = None):
    """A group's training segment (the reference: train_until_done over CoupledArmSystem.train_step)."""
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    ks, kp = to_kernel(system, states, inputs)
    ks = segment_call(system, trials_per_segment, interpret)(ks, kp)
    return from_kernel(system, ks, states, inputs.params.predictor.kind)

"""Per-lane forms of the fused kernels' building blocks (chapters 3 and 4) for Pallas' Triton backend
(models.md §1.1-1.2): arrays padded to power-of-two lane counts, every value computed from the lane index, no slicing or
concatenation (docs/fused_segment_kernel.md). Padding lanes hold 0, so sums over lanes equal the
reference's sums over units (to float rounding: the order of the additions differs).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from imjax.core import actor_critic, indexing, rbf
from imjax.envs import arm2d


def padded(n: int) -> int:
    """The power of two ≥ n."""
    return 1 << max(0, math.ceil(math.log2(n)))


def grid_at(grid: rbf.RBFGrid, xs, unit) -> jnp.ndarray:
    """Activations of the grid's units numbered `unit` (an int32 array of any shape, row-major unit
    indices as rbf.activations orders them) for the input xs (one scalar per dimension), 0 where
    unit ≥ n_units (§1.1).

    Each unit index is split into per-dimension indices by // and %, and its activation is the
    product of the per-dimension Gaussians, as rbf.activations' outer product gives it.
    """
    act = (unit < grid.n_units).astype(jnp.float32)
    stride = grid.n_units
    for x, a, b, k, s in zip(xs, grid.lo, grid.hi, grid.sizes, grid.widths()):
        stride //= k
        index = (unit // stride) % k
        centre = a + index.astype(jnp.float32) * jnp.float32((b - a) / (k - 1))
        act = act * jnp.exp(-((jnp.clip(x, a, b) - centre) ** 2) / (2.0 * s * s))
    return act


def grid_features(grid: rbf.RBFGrid, xs, lanes: int | None = None, offset=0) -> jnp.ndarray:
    """[lanes] activations of the grid's units (§1.1) in the reference order (row-major unit index =
    offset + lane), 0 on units ≥ n_units. xs: the input's coordinates as scalars (one per dimension);
    offset (int, may be traced) selects a chunk of the units."""
    lanes = padded(grid.n_units) if lanes is None else lanes
    return grid_at(grid, xs, jax.lax.iota(jnp.int32, lanes) + offset)


def lane_dot(w, feat) -> jnp.ndarray:
    """Σ_lanes w · feat along the last axis (the reference's w @ a)."""
    return jnp.sum(w * feat, axis=-1)


def first_true(ok):
    """The index of the first true lane of ok [n] (the last lane if none is): argmax without argmax."""
    n = ok.shape[0]
    lane = jax.lax.iota(jnp.int32, n)
    ok = ok.astype(jnp.int32)
    return jnp.where(jnp.max(ok) > 0, jnp.min(jnp.where(ok > 0, lane, n)), n - 1)


def hand_touches(alpha, beta, cx, cy, radius):
    """arm2d.touches with the joint angles (degrees) and the object's centre as separate values
    (scalars or arrays of one shape), so that no [..., 2] array is sliced (§3.1)."""
    hx, hy = arm2d.hand_xy(alpha, beta)
    dx, dy = hx - cx, hy - cy
    return dx * dx + dy * dy <= radius * radius


def start_from_uniform(ua, ub, cx, cy, radius):
    """arm2d.start_from_uniform from the candidates' uniforms for α (ua [n]) and β (ub [n]): the first
    candidate whose hand does not touch the object, the last if all do -> (α, β) scalars."""
    ca = arm2d.JOINT_LO + (arm2d.JOINT_HI - arm2d.JOINT_LO) * ua
    cb = arm2d.JOINT_LO + (arm2d.JOINT_HI - arm2d.JOINT_LO) * ub
    pick = first_true(~hand_touches(ca, cb, cx, cy, radius))
    return lane(ca, pick), lane(cb, pick)


def history_push_row(row, count, k, error, gate, size: int):
    """history_push on expert k's row alone ([lanes]) -> (the row, count [n_tasks])."""
    lane = jax.lax.iota(jnp.int32, row.shape[0])
    slot = (lane == indexing.take(count, k) % size) & gate
    return jnp.where(slot, error, row), indexing.add_at(count, k, jnp.max(slot.astype(jnp.int32)))


def history_push(errors, count, k, error, gate, size: int):
    """signals.history_push on a history padded to a power-of-two lane count: errors [n_tasks, lanes],
    the ring's live slots are lanes < size (= 2T); no reduce_or (§1.4)."""
    row, count = history_push_row(indexing.take(errors, k), count, k, error, gate, size)
    return indexing.set_at(errors, k, row), count


def pei_row(row, c, mode, size: int):
    """pei from expert k's row ([lanes]) and its count c."""
    window = size // 2
    lane = jax.lax.iota(jnp.int32, row.shape[0])
    ages = (c - 1 - lane) % size  # 0 = newest
    live = lane < size
    row = jnp.abs(row)
    mean_new = jnp.sum(jnp.where(live & (ages < window), row, 0.0)) / window
    mean_old = jnp.sum(jnp.where(live & (ages >= window), row, 0.0)) / window
    signed = mean_old - mean_new
    value = jnp.where(mode == 0, jnp.abs(signed), jnp.where(mode == 1, signed, jnp.maximum(signed, 0.0)))
    return jnp.where(c >= size, value, 0.0)


def pei(errors, count, k, mode, size: int):
    """signals.pei on the padded history (lanes ≥ size are never read)."""
    return pei_row(indexing.take(errors, k), indexing.take(count, k), mode, size)


def expert_select(stack: actor_critic.ExpertState, k) -> actor_critic.ExpertState:
    """actor_critic.select as a one-hot take (a[k] with a traced k does not lower)."""
    return jax.tree.map(lambda a: indexing.take(a, k), stack)


def expert_put(stack: actor_critic.ExpertState, k, expert: actor_critic.ExpertState) -> actor_critic.ExpertState:
    """actor_critic.put as a one-hot blend."""
    return jax.tree.map(lambda a, e: indexing.set_at(a, k, e), stack, expert)


def actor_output(expert: actor_critic.ExpertState, feat) -> jnp.ndarray:
    """o = σ(b + W a) (§1.2) with the product as multiply + sum (Triton's dot wants 2-D ≥ 16 operands)."""
    return jax.nn.sigmoid(expert.actor_b + lane_dot(expert.actor_w, feat))


def value(expert: actor_critic.ExpertState, feat) -> jnp.ndarray:
    """V = w · a (§1.2)."""
    return lane_dot(expert.critic_w, feat)


def lane(v, j):
    """v[j] of a small vector (static or traced j) as a reduction (no slicing in Triton)."""
    return jnp.sum(jnp.where(jax.lax.iota(jnp.int32, v.shape[0]) == j, v, jnp.zeros_like(v)))


def vector(*xs):
    """[len(xs)] from scalars (no stack in Triton): a chain of wheres over the lane index."""
    index = jax.lax.iota(jnp.int32, len(xs))
    out = jnp.zeros((len(xs),), jnp.asarray(xs[0]).dtype) + xs[-1]
    for j in range(len(xs) - 2, -1, -1):
        out = jnp.where(index == j, xs[j], out)
    return out


def traced_index(zero):
    """idx(i): i as an int32 index derived from a traced zero (a Python int as a ref index does not vmap,
    and a constant one leaves constants in the vmapped loop body, which jax's while discharge refuses)."""
    return lambda i: zero + i


def row_mask(k, n):
    """[n] float one-hot of row k."""
    return (jax.lax.iota(jnp.int32, n) == k).astype(jnp.float32)


def pad_last(a, n):
    """a with its last axis zero-padded to n."""
    return jnp.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, n - a.shape[-1])])


def columns(*cols, n):
    """[B] columns -> [B, n] (zero-filled on the right)."""
    return pad_last(jnp.stack(cols, axis=-1), n)

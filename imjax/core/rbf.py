"""Gaussian radial-basis-function grids (models.md §1.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import backend


@dataclass(frozen=True)
class RBFGrid:
    """A full Cartesian grid of Gaussian units over a box (static structure, hashable).

    lo, hi: per-dimension range; sizes: units per dimension (k_d ≥ 2). Units are ordered
    row-major: the first dimension varies slowest.
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    sizes: tuple[int, ...]

    def __post_init__(self) -> None:
        if not (len(self.lo) == len(self.hi) == len(self.sizes)):
            raise ValueError("RBFGrid: lo, hi and sizes must have the same length")
        for d, (a, b, k) in enumerate(zip(self.lo, self.hi, self.sizes)):
            if k < 2 or not b > a:
                raise ValueError(f"RBFGrid dimension {d}: need k >= 2 and hi > lo, got k={k}, [{a}, {b}]")

    @property
    def n_units(self) -> int:
        return math.prod(self.sizes)

    @property
    def ndim(self) -> int:
        return len(self.sizes)

    def widths(self) -> tuple[float, ...]:
        """s_d = (Δ_d/2)/sqrt(2 ln 2): half-way between neighbours each unit gives 0.5 (§1.1)."""
        return tuple(((b - a) / (k - 1) / 2) / math.sqrt(2 * math.log(2)) for a, b, k in
                     zip(self.lo, self.hi, self.sizes))


def axis_activations(grid: RBFGrid, x: jnp.ndarray) -> list[jnp.ndarray]:
    """Per-dimension activations exp(-(x_d - c_id)²/(2 s_d²)), x: [ndim] -> list of [k_d]."""
    out = []
    for d, (a, b, k, s) in enumerate(zip(grid.lo, grid.hi, grid.sizes, grid.widths())):
        centres = jnp.linspace(a, b, k, dtype=jnp.float32)
        xd = jnp.clip(x[d], a, b)
        out.append(jnp.exp(-((xd - centres) ** 2) / (2.0 * s * s)))
    return out


def activations(grid: RBFGrid, x: jnp.ndarray) -> jnp.ndarray:
    """Activation of every unit of the grid for input x ([ndim]) -> [n_units] (§1.1).

    The Gaussian of a sum of squares factorises, so the full grid is the outer product of the
    per-dimension activations (inputs clipped to [lo, hi] first): unit (i_1, ..., i_n) gets
    ((a_1[i_1] a_2[i_2]) a_3[i_3]) ... a_n[i_n], multiplied in that order.
    """
    axes = axis_activations(grid, x)
    if backend.cpu_default(ONE_HOT_OUTER_PRODUCT):
        return _outer_by_one_hot(grid, axes)
    return _outer_by_broadcast(axes)


# speed only (the same bits): on the CPU the outer product spreads each axis's activations over the units with
# a one-hot matrix product, then multiplies them element-wise. XLA:CPU compiles the broadcast-and-reshape form
# into per-element index arithmetic that every consumer recomputes (exp. 1's 5^4 grid: ~7× slower;
# docs/decisions.md "Chapter 6: the RBF outer product on the CPU"). None: one-hot on the CPU, broadcast elsewhere.
ONE_HOT_OUTER_PRODUCT: bool | None = None


def _outer_by_broadcast(axes: list[jnp.ndarray]) -> jnp.ndarray:
    act = axes[0]
    for a in axes[1:]:
        act = (act[:, None] * a[None, :]).reshape(-1)
    return act


def _unit_indices(sizes: tuple[int, ...]) -> np.ndarray:
    """[n_units, ndim]: each unit's index along each dimension, row-major (the first varies slowest)."""
    return np.stack(np.unravel_index(np.arange(math.prod(sizes)), sizes), axis=1)


def _outer_by_one_hot(grid: RBFGrid, axes: list[jnp.ndarray]) -> jnp.ndarray:
    """The outer product as _outer_by_broadcast's, bit for bit: a_d @ one_hot_d puts a_d[i_d] at every unit
    exactly (one term × 1, the others × 0, in full f32 precision), then the same products in the same order."""
    idx = _unit_indices(grid.sizes)
    act = None
    for d, a in enumerate(axes):
        spread = jnp.dot(a, jnp.asarray(np.eye(grid.sizes[d], dtype=np.float32)[:, idx[:, d]]),
                         precision=jax.lax.Precision.HIGHEST)
        act = spread if act is None else act * spread
    return act


def weighted_activation_sum(grid: RBFGrid, xs: jnp.ndarray, weights: jnp.ndarray) -> jnp.ndarray:
    """Σ_t w_t a(x_t) over a sequence of inputs xs [T, ndim] with weights [T] -> [n_units].

    Computed without forming the T × n_units activations: the grid's dimensions are split in two
    halves, each half's activations are outer products of its per-dimension activations
    ([T, n_first], [T, n_second]), and the sum is one [n_first, T] × [T, n_second] product.
    """
    axes = jax.vmap(lambda x: jnp.concatenate(axis_activations(grid, x)))(xs)  # [T, Σ k_d]
    offsets = [0]
    for k in grid.sizes:
        offsets.append(offsets[-1] + k)
    per_dim = [axes[:, offsets[d]:offsets[d + 1]] for d in range(grid.ndim)]

    def outer(parts):
        acc = parts[0]
        for a in parts[1:]:
            acc = (acc[:, :, None] * a[:, None, :]).reshape(acc.shape[0], -1)
        return acc

    half = max(1, grid.ndim // 2)
    first = outer(per_dim[:half]) * weights[:, None]
    if half == grid.ndim:
        return jnp.sum(first, axis=0)
    return (first.T @ outer(per_dim[half:])).reshape(-1)

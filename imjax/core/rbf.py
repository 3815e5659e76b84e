"""Gaussian radial-basis-function grids (SPEC.md §1.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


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


def _stacked_axes(grid: RBFGrid):
    """Centres, 2 s², clip bounds and input dimension of every unit of every axis, as [Σ k_d] constants."""
    centres, two_s2, lo, hi, dim = [], [], [], [], []
    for d, (a, b, k, s) in enumerate(zip(grid.lo, grid.hi, grid.sizes, grid.widths())):
        centres.append(np.linspace(a, b, k, dtype=np.float32))
        for lst, v in ((two_s2, 2.0 * s * s), (lo, a), (hi, b), (dim, d)):
            lst.append(np.full((k,), v))
    return (np.concatenate(centres), np.concatenate(two_s2).astype(np.float32), np.concatenate(lo).astype(np.float32),
            np.concatenate(hi).astype(np.float32), np.concatenate(dim).astype(np.int32))


def stacked_axis_activations(grid: RBFGrid, x: jnp.ndarray) -> jnp.ndarray:
    """All per-dimension activations exp(-(x_d - c_id)²/(2 s_d²)) in one vector [Σ k_d] (inputs clipped).

    One elementwise expression for every axis (one fused kernel, not one per dimension).
    """
    centres, two_s2, lo, hi, dim = _stacked_axes(grid)
    xd = jnp.clip(jnp.asarray(x, jnp.float32)[dim], lo, hi)
    return jnp.exp(-((xd - centres) ** 2) / two_s2)


def axis_activations(grid: RBFGrid, x: jnp.ndarray) -> list[jnp.ndarray]:
    """Per-dimension activations, x: [ndim] -> list of [k_d] (§1.1)."""
    stacked = stacked_axis_activations(grid, x)
    offsets = np.cumsum((0,) + grid.sizes)
    return [stacked[offsets[d]:offsets[d + 1]] for d in range(grid.ndim)]


def activations(grid: RBFGrid, x: jnp.ndarray) -> jnp.ndarray:
    """Activation of every unit of the grid for input x ([ndim]) -> [n_units] (§1.1).

    The Gaussian of a sum of squares factorises, so the full grid is the outer product of the
    per-dimension activations (inputs clipped to [lo, hi] first).
    """
    axes = axis_activations(grid, x)
    act = axes[0]
    for a in axes[1:]:
        act = (act[:, None] * a[None, :]).reshape(-1)
    return act


def weighted_activation_sum(grid: RBFGrid, xs: jnp.ndarray, weights: jnp.ndarray) -> jnp.ndarray:
    """Σ_t w_t a(x_t) over a sequence of inputs xs [T, ndim] with weights [T] -> [n_units].

    Computed without forming the T × n_units activations: the grid's dimensions are split in two
    halves, each half's activations are outer products of its per-dimension activations
    ([T, n_first], [T, n_second]), and the sum is one [n_first, T] × [T, n_second] product.
    """
    axes = jax.vmap(lambda x: stacked_axis_activations(grid, x))(xs)  # [T, Σ k_d]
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

"""Softmax selector over exponential-moving-average values, and the uniform one (models.md §1.3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from imjax.core import indexing


def init(n_units: int) -> jnp.ndarray:
    """Values Q_k, all 0 at start -> [n_units]."""
    return jnp.zeros((n_units,), jnp.float32)


def probabilities(q: jnp.ndarray, tau, mask=None) -> jnp.ndarray:
    """P_k = exp(Q_k/τ) / Σ_i exp(Q_i/τ), computed stably (max subtracted). mask [n] bool: only those
    units take part (the others get P = 0: a system padded to a larger one's units)."""
    if mask is None:
        z = (q - jnp.max(q)) / tau
        e = jnp.exp(z)
    else:
        z = (q - jnp.max(jnp.where(mask, q, -jnp.inf))) / tau
        e = jnp.where(mask, jnp.exp(jnp.where(mask, z, 0.0)), 0.0)
    return e / jnp.sum(e)


def draw_from_uniform(u, q: jnp.ndarray, tau, uniform=False, mask=None) -> jnp.ndarray:
    """Index of the selected unit (int32) from one U[0, 1) sample u, by the inverse CDF.

    uniform=True is the RND selector (nothing learnt). Taking u rather than a key lets a caller
    draw all of a step's random numbers at once. mask: as in `probabilities`; units outside it have
    P = 0, so the draw among the others is the unpadded system's (the inverse CDF skips them).
    """
    n = q.shape[0]
    if mask is None:
        flat = jnp.full_like(q, 1.0 / n)
        last = n - 1
    else:
        flat = jnp.where(mask, 1.0 / jnp.sum(mask.astype(q.dtype)), 0.0)
        last = jnp.max(jnp.where(mask, jnp.arange(n), 0))
    p = jnp.where(uniform, flat, probabilities(q, tau, mask))
    below = jnp.cumsum(p) <= u * jnp.sum(p)
    return jnp.minimum(jnp.sum(below), last).astype(jnp.int32)


def draw(key: jax.Array, q: jnp.ndarray, tau, uniform=False, mask=None) -> jnp.ndarray:
    """Index of the selected unit, P_k = softmax(Q/τ)_k (or uniform), from a key."""
    return draw_from_uniform(jax.random.uniform(key), q, tau, uniform, mask)


def update(q: jnp.ndarray, k: jnp.ndarray, r, alpha, gate=1.0) -> jnp.ndarray:
    """Q_k ← Q_k + α (r - Q_k) for the selected unit only (gate 0: unchanged)."""
    return indexing.add_at(q, k, gate * alpha * (r - indexing.take(q, k)))

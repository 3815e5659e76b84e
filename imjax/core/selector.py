"""Softmax selector over exponential-moving-average values, and the uniform one (SPEC.md §1.3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def init(n_units: int) -> jnp.ndarray:
    """Values Q_k, all 0 at start -> [n_units]."""
    return jnp.zeros((n_units,), jnp.float32)


def probabilities(q: jnp.ndarray, tau) -> jnp.ndarray:
    """P_k = exp(Q_k/τ) / Σ_i exp(Q_i/τ), computed stably (max subtracted)."""
    z = (q - jnp.max(q)) / tau
    e = jnp.exp(z)
    return e / jnp.sum(e)


def draw(key: jax.Array, q: jnp.ndarray, tau, uniform=False) -> jnp.ndarray:
    """Index of the selected unit (int32); uniform=True is the RND selector (nothing learnt)."""
    p = jnp.where(uniform, jnp.full_like(q, 1.0 / q.shape[0]), probabilities(q, tau))
    return jax.random.choice(key, q.shape[0], p=p).astype(jnp.int32)


def update(q: jnp.ndarray, k: jnp.ndarray, r, alpha, gate=1.0) -> jnp.ndarray:
    """Q_k ← Q_k + α (r - Q_k) for the selected unit only (gate 0: unchanged)."""
    return q.at[k].add(gate * alpha * (r - q[k]))

"""One-hot indexing of small arrays along their first axis.

Under vmap, ``a[k]`` and ``a.at[k].add(v)`` with a per-replication k become gather and scatter
operations, each its own kernel inside the step loop. For the small per-task arrays (selector
values, error histories, TP weights, object centres) a one-hot product is elementwise and fuses
with its neighbours; it gives the same values (a sum of one non-zero term).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _mask(k, a: jnp.ndarray) -> jnp.ndarray:
    m = jax.nn.one_hot(k, a.shape[0], dtype=a.dtype)
    return m.reshape(m.shape + (1,) * (a.ndim - 1))


def take(a: jnp.ndarray, k) -> jnp.ndarray:
    """a[k] for a small array a (first axis indexed by the int k)."""
    return jnp.sum(_mask(k, a) * a, axis=0)


def add_at(a: jnp.ndarray, k, v) -> jnp.ndarray:
    """a.at[k].add(v) for a small array a."""
    return a + _mask(k, a) * jnp.asarray(v, a.dtype)


def set_at(a: jnp.ndarray, k, v) -> jnp.ndarray:
    """a.at[k].set(v) for a small array a."""
    m = _mask(k, a)
    return a * (1 - m) + m * jnp.asarray(v, a.dtype)

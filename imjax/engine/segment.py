"""Pieces every experiment's segment function shares (DESIGN.md: train a segment, then test)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def pad_rows(tree, n_rows: int, multiple: int):
    """Every array of tree (leading axis n_rows) padded to a multiple of `multiple` rows with copies of
    row 0 (the caller drops them from the outputs)."""
    pad = (-n_rows) % multiple
    if pad == 0:
        return tree
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[:1], pad, axis=0)]), tree)


def train_until_done(states: dict, step, trials_per_segment: int, steps_per_iteration: int = 1) -> dict:
    """One while_loop over all groups: step(states) -> states until every replication of every group
    has finished trials_per_segment trials (a finished replication idles, unchanged, inside step).

    steps_per_iteration > 1 unrolls that many steps per loop iteration.
    """

    def cond(c):
        return jnp.any(jnp.stack([jnp.any(s.trials_done < trials_per_segment) for s in c.values()]))

    def body(c):
        for _ in range(steps_per_iteration):
            c = step(c)
        return c

    return jax.lax.while_loop(cond, body, states)


def segment_test_keys(test_key_data: jnp.ndarray, segment_index) -> jax.Array:
    """Keys of a segment's tests, one per replication: fold_in(test key, segment index)."""
    return jax.vmap(lambda kd: jax.random.fold_in(jax.random.wrap_key_data(kd), segment_index))(test_key_data)

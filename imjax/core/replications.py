"""The replication axis. The engine vmaps a group's ``train_step`` over its replications under the axis name
REPLICATIONS (engine/segment.py). A step can then ask whether something happened in any replication
(``any_replication``) and branch on the answer, skipping work that no replication needs in that step."""

from __future__ import annotations

import jax
import jax.numpy as jnp

REPLICATIONS = "replications"


def any_replication(x) -> jnp.ndarray:
    """Whether the bool x holds in any replication of the engine's vmapped group. The result is unbatched,
    so a ``lax.cond`` on it stays a branch instead of computing both sides. Outside that vmap (a test's
    own vmap, a single replication) it is x itself."""
    try:
        return jax.lax.psum(jnp.asarray(x, jnp.int32), REPLICATIONS) > 0
    except NameError:  # the axis name is unbound
        return jnp.asarray(x, bool)


def if_any_replication(x, fn, value):
    """fn(value) where the bool x holds in some replication of the group (any_replication), else value, which
    fn maps to a value of the same structure. A while_loop of 0 or 1 iterations, not a ``lax.cond``: XLA's
    CPU code updates a loop's carry in place, where a conditional's pass-through branch copies it
    (docs/decisions.md "Chapter 6: exp. 1's step on the CPU")."""
    return jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.array(False), fn(c[1])), (any_replication(x), value))[1]


def only_where(x, fn, value, *operands):
    """fn(value, *operands) where the bool x holds, value elsewhere (fn maps value to a value of the same
    structure). Under a vmap (the engine's over a group's replications), fn runs only for the replications
    where x holds, two at a time: a while_loop over pairs of them that reads and writes their rows of the
    batched value in place, so a step in which 1 of 60 replications needs the work pays for 2, not 60
    (docs/decisions.md "Chapter 6: level 1 for only the replications with an event"). Pairs, not single
    rows: XLA compiles some element-wise chains of a batch of one as of an unbatched value, with other
    roundings; a batch of two gets the arithmetic of any larger batch, so the arrays are the same, bit for
    bit, as fn vmapped over the whole group. fn must take everything batched it reads as operands (a
    custom_vmap rule sees only its arguments)."""

    @jax.custom_batching.custom_vmap
    def apply(x, value, operands):
        return jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.array(False), fn(c[1], *operands)),
                                  (jnp.asarray(x, bool), value))[1]

    @apply.def_vmap
    def rule(axis_size, in_batched, x, value, operands):
        def batched(tree, flags):
            return jax.tree.map(lambda a, b: a if b else jnp.broadcast_to(a, (axis_size,) + jnp.shape(a)), tree, flags)

        x, value, operands = (batched(t, f) for t, f in zip((x, value, operands), in_batched))
        if axis_size == 1:
            return apply(x[0], *jax.tree.map(lambda a: a[0], (value, operands))), jax.tree.map(lambda _: False, value)
        count = jnp.sum(x.astype(jnp.int32))
        rows = jnp.nonzero(x, size=axis_size)[0].astype(jnp.int32)  # the replications where x holds, first

        def pair(c):
            i, out = c
            first = rows[2 * i]
            second_used = 2 * i + 1 < count
            # an odd count's last pair: any other row, computed and written back unchanged
            second = jnp.where(second_used, rows[jnp.minimum(2 * i + 1, axis_size - 1)], (first + 1) % axis_size)
            take2 = lambda a: jnp.stack([a[first], a[second]])  # noqa: E731
            new = jax.vmap(fn)(jax.tree.map(take2, out), *jax.tree.map(take2, operands))

            def put2(a, b):
                a = a.at[first].set(b[0])
                return a.at[second].set(jnp.where(second_used, b[1], a[second]))

            return i + 1, jax.tree.map(put2, out, new)

        out = jax.lax.while_loop(lambda c: 2 * c[0] < count, pair, (jnp.int32(0), value))[1]
        return out, jax.tree.map(lambda _: True, out)

    return apply(x, value, operands)


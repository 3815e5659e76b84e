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


def skips_rare_work(setting: bool | None) -> bool:
    """Whether a system runs its rarely needed work under if_any_replication: `setting`, or where it is None, on
    where JAX's default backend is the CPU and off elsewhere (on a GPU the loop's predicate goes to the host
    every step, which costs more than the work saved: docs/decisions.md, grail.QUIET_STEP_SKIP)."""
    return jax.default_backend() == "cpu" if setting is None else bool(setting)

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

"""Speed settings that depend on the backend. A setting of None means "on where JAX's default backend is the
CPU, off elsewhere"; True or False forces it. Every such setting gives the same arrays either way: they choose
only how XLA computes them (docs/decisions.md)."""

from __future__ import annotations

import jax


def cpu_default(setting: bool | None) -> bool:
    """`setting`, or where it is None, whether JAX's default backend is the CPU. Used by the CPU-only speed
    settings: rbf.ONE_HOT_OUTER_PRODUCT, grail.QUIET_STEP_SKIP, icub_goal_expert.TRIAL_END_SKIP (the last two
    skip rare work under replications.if_any_replication/only_where, whose loop predicate would go to the host
    every step on a GPU, costing more than the work saved)."""
    return jax.default_backend() == "cpu" if setting is None else bool(setting)

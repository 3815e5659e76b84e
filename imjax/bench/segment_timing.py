"""Timing one training segment of a plan, the measurement the chapters' benches make, and the loop floor
(an empty while_loop iteration) their sequential steps are compared with."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from imjax.engine.plan import Plan
from imjax.engine.runner import SegmentRunner


def time_training_segment(plan: Plan) -> tuple[dict, dict]:
    """Compile, run one warm-up segment, then time one more: (figures, that segment's metrics by row).

    figures: compile and segment seconds, replication-steps/s (Σ steps / time) and the sequential
    step (time / while-loop iterations, i.e. / the largest step count of a replication).
    """
    runner = SegmentRunner(plan)
    state = runner.initial_state()
    t0 = time.perf_counter()
    runner.compile(state)
    compile_s = time.perf_counter() - t0
    state, m = runner.segment(state, 0)
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    state, m = runner.segment(state, 1)
    jax.block_until_ready(m)
    seconds = time.perf_counter() - t0
    rows = runner.rows_of(m)
    steps = rows["steps"]
    return {"batch": plan.n_rows, "compile_seconds": compile_s, "segment_seconds": seconds,
            "replication_steps": int(steps.sum()), "loop_iterations": int(steps.max()),
            "replication_steps_per_second": float(steps.sum() / seconds),
            "sequential_step_seconds": float(seconds / steps.max())}, rows


def empty_loop_seconds(n: int = 20000) -> float:
    """Cost of one iteration of an (almost) empty lax.while_loop on the default device."""
    @jax.jit
    def loop(x):
        return jax.lax.while_loop(lambda c: c[0] < n, lambda c: (c[0] + 1, c[1] * 1.0000001), (0, x))[1]

    x = jnp.ones(())
    loop(x).block_until_ready()
    t0 = time.perf_counter()
    loop(x).block_until_ready()
    return (time.perf_counter() - t0) / n

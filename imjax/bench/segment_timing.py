"""Timing one training segment of a plan: the measurement both `imjax bench ch4` and `ch5` make."""

from __future__ import annotations

import time

import jax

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

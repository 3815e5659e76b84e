"""`imjax bench ch3`: replication-steps per second of the chapter-3 training loop (models.md §2).

For each batch size B, a batch whose (set-up, condition) mix is that of the full run (every 360/B-th row
of configs/ch3_full.toml's table), one warm-up segment, then one timed training segment of --trials trials (no test):
replication-steps/s = Σ steps / time; sequential step = time / while-loop iterations (the largest step
count in the batch). Also: compile time, the device's empty while_loop iteration (the loop floor), a
plain NumPy loop over one replication (set-up 1, intrinsic) for the ratio, and the full run's time
extrapolated from the largest batch.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from imjax.bench import add_common, batch_sizes, write_json
from imjax.bench.numpy_ch3 import run_intrinsic
from imjax.bench.segment_timing import empty_loop_seconds, time_training_segment
from imjax.config import override
from imjax.engine.runner import device_description
from imjax.experiments import ch3
from imjax.experiments.runs import load_config

FULL = Path(__file__).resolve().parents[2] / "configs" / "ch3_full.toml"


def bench_batch(full: ch3.Ch3Config, batch: int, trials: int) -> dict:
    """One batch of the full run's rows (its (set-up, condition) mix kept), segments of `trials` trials."""
    cfg = override(full, "protocol.trials_per_segment", trials)
    cfg = override(cfg, "protocol.trials", trials * 2)
    table = ch3.replication_table(cfg)
    idx = np.linspace(0, len(table) - 1, batch).round().astype(int) if batch < len(table) else np.arange(len(table))
    sub = ch3.build_plan(cfg, [table[i] for i in idx], test_trials=0)  # the training loop alone
    figures, _ = time_training_segment(sub)
    return {**figures, "groups": {g: len(i) for g, i in sub.groups.items()}}


def add_arguments(p) -> None:
    add_common(p, "1,64,360", 20, "trials per measured segment")
    p.add_argument("--numpy-steps", type=int, default=2000, help="steps of the NumPy reference loop (default: %(default)s)")


def main(args) -> dict:
    full = load_config(FULL)
    dev = device_description(jax.local_devices())
    print(f"device: {dev}", flush=True)
    empty = empty_loop_seconds()
    print(f"empty while_loop iteration: {empty * 1e6:.2f} µs", flush=True)
    ref = run_intrinsic(args.numpy_steps)
    print(f"NumPy loop, 1 replication (set-up 1, intrinsic): {ref['steps_per_second']:,.0f} replication-steps/s",
          flush=True)
    results = []
    for b in batch_sizes(args.batches):
        r = bench_batch(full, b, args.trials)
        r["ratio_vs_numpy"] = r["replication_steps_per_second"] / ref["steps_per_second"]
        r["step_over_empty_loop"] = r["sequential_step_seconds"] / empty
        results.append(r)
        print(f"batch {r['batch']:5d}: {r['replication_steps_per_second']:>12,.0f} replication-steps/s | "
              f"sequential step {r['sequential_step_seconds'] * 1e6:8.1f} µs ({r['step_over_empty_loop']:.0f}× empty loop) "
              f"| compile {r['compile_seconds']:.1f} s | {r['ratio_vs_numpy']:,.1f}× NumPy", flush=True)
    last = results[-1]
    # the full run: every replication steps through trials × (steps per trial) in its loop
    per_trial = last["loop_iterations"] / args.trials
    full_s = full.protocol.trials * per_trial * last["sequential_step_seconds"] * max(1, len(ch3.replication_table(full))
                                                                                     / last["batch"])
    print(f"full run ({full.protocol.trials:,} trials, {per_trial:.1f} loop steps per trial as measured): "
          f"≈ {full_s / 3600:.1f} h at batch {last['batch']}", flush=True)
    out = {"device": dev, "jax": jax.__version__, "empty_loop_seconds": empty, "numpy_reference": ref,
           "trials_per_segment": args.trials, "batches": results, "full_run_seconds_estimate": full_s}
    write_json(args.out, out)
    return out

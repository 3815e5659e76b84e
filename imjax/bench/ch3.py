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
from imjax.kernels import dispatch

FULL = Path(__file__).resolve().parents[2] / "configs" / "ch3_full.toml"


def bench_batch(full: ch3.Ch3Config, batch: int, trials: int, step_kernel: str = "auto") -> dict:
    """One batch of the full run's rows (its (set-up, condition) mix kept), segments of `trials` trials."""
    cfg = override(full, "engine.step_kernel", step_kernel)
    cfg = override(cfg, "protocol.trials_per_segment", trials)
    cfg = override(cfg, "protocol.trials", trials * 2)
    table = ch3.replication_table(cfg)
    idx = np.linspace(0, len(table) - 1, batch).round().astype(int) if batch < len(table) else np.arange(len(table))
    sub = ch3.build_plan(cfg, [table[i] for i in idx], test_trials=0)  # the training loop alone
    figures, rows = time_training_segment(sub)
    return {**figures, "groups": {g: len(i) for g, i in sub.groups.items()}, **sub.engine}, rows


def step_kernels(text: str) -> list[str]:
    """--step-kernel's comma-separated engines, each one of dispatch.STEP_KERNELS."""
    kernels = [k.strip() for k in text.split(",")]
    bad = [k for k in kernels if k not in dispatch.STEP_KERNELS]
    if bad:
        raise ValueError(f"--step-kernel: {bad} not among {dispatch.STEP_KERNELS}")
    return kernels


def agreement(rows_a: dict, rows_b: dict) -> dict:
    """How two engines' timed segments of the same replications agree: the same trajectories give the same
    steps and trials eaten per replication (integers) and event reinforcements to float rounding."""
    return {"same_steps": bool(np.array_equal(rows_a["steps"], rows_b["steps"])),
            "same_eaten": bool(np.array_equal(rows_a["eaten_trials"], rows_b["eaten_trials"])),
            "max_reward_event_difference": float(np.max(np.abs(rows_a["reward_events_per_step"]
                                                                - rows_b["reward_events_per_step"])))}


def add_arguments(p) -> None:
    add_common(p, "1,64,360", 20, "trials per measured segment")
    p.add_argument("--numpy-steps", type=int, default=2000, help="steps of the NumPy reference loop (default: %(default)s)")
    p.add_argument("--step-kernel", default="auto",
                   help="the training loop in XLA (xla) or as one Pallas kernel per set-up (pallas; auto: pallas on a "
                        "GPU); several, comma-separated (xla,pallas), are timed one after the other on each batch, "
                        "with their ratio and whether their trajectories agree (default: %(default)s)")


def main(args) -> dict:
    kernels = step_kernels(args.step_kernel)
    full = load_config(FULL)
    dev = device_description(jax.local_devices())
    print(f"device: {dev}", flush=True)
    empty = empty_loop_seconds()
    print(f"empty while_loop iteration: {empty * 1e6:.2f} µs", flush=True)
    ref = run_intrinsic(args.numpy_steps)
    print(f"NumPy loop, 1 replication (set-up 1, intrinsic): {ref['steps_per_second']:,.0f} replication-steps/s",
          flush=True)
    results, comparisons = [], []
    for b in batch_sizes(args.batches):
        timed = []
        for kernel in kernels:
            r, rows = bench_batch(full, b, args.trials, kernel)
            r["ratio_vs_numpy"] = r["replication_steps_per_second"] / ref["steps_per_second"]
            r["step_over_empty_loop"] = r["sequential_step_seconds"] / empty
            results.append(r)
            timed.append((r, rows))
            print(f"batch {r['batch']:5d} ({r['step_kernel']}): {r['replication_steps_per_second']:>12,.0f} "
                  f"replication-steps/s | sequential step {r['sequential_step_seconds'] * 1e6:8.1f} µs "
                  f"({r['step_over_empty_loop']:.0f}× empty loop) | compile {r['compile_seconds']:.1f} s | "
                  f"{r['ratio_vs_numpy']:,.1f}× NumPy", flush=True)
        for (r0, rows0), (r1, rows1) in zip(timed, timed[1:]):
            c = {"batch": b, "engines": [r0["step_kernel"], r1["step_kernel"]],
                 "speed_ratio": r1["replication_steps_per_second"] / r0["replication_steps_per_second"],
                 **agreement(rows0, rows1)}
            comparisons.append(c)
            print(f"batch {b:5d}: {c['engines'][1]} / {c['engines'][0]} = {c['speed_ratio']:.2f}× | same steps "
                  f"{c['same_steps']}, same trials eaten {c['same_eaten']}, event reinforcements within "
                  f"{c['max_reward_event_difference']:.1e}", flush=True)
    last = results[-1]
    # the full run: every replication steps through trials × (steps per trial) in its loop
    per_trial = last["loop_iterations"] / args.trials
    full_s = full.protocol.trials * per_trial * last["sequential_step_seconds"] * max(1, len(ch3.replication_table(full))
                                                                                     / last["batch"])
    print(f"full run ({full.protocol.trials:,} trials, {per_trial:.1f} loop steps per trial as measured): "
          f"≈ {full_s / 3600:.1f} h at batch {last['batch']}", flush=True)
    out = {"device": dev, "jax": jax.__version__, "step_kernel": args.step_kernel, "empty_loop_seconds": empty,
           "numpy_reference": ref, "trials_per_segment": args.trials, "batches": results, "comparisons": comparisons,
           "full_run_seconds_estimate": full_s}
    write_json(args.out, out)
    return out

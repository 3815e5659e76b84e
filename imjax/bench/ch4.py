"""`imjax bench ch4`: replication-steps per second of the chapter-4 training loop (models.md §3).

For each batch size B, a batch whose condition mix is that of the full sweep (every 2520/B-th row
of the 14-condition table), one warm-up segment, then one timed segment of --trials trials:
replication-steps/s = Σ steps / time; sequential step = time / while-loop iterations (the
largest step count in the batch). Also: compile time, the device's empty while_loop iteration,
and a plain NumPy loop over one replication (TP-PEI) for the ratio.
"""

from __future__ import annotations

import jax
import numpy as np

from imjax.bench import add_common, batch_sizes, write_json
from imjax.bench.numpy_reference import run_tp_pei
from imjax.bench.segment_timing import empty_loop_seconds, time_training_segment
from imjax.engine.runner import device_description
from imjax.experiments import ch4
from imjax.kernels import dispatch


def bench_config(trials: int, grouping: str = "auto", steps_per_iteration: int = 1,
                 step_kernel: str = "auto") -> ch4.Ch4Config:
    """The full sweep's config with short segments of `trials` trials and no tests."""
    return ch4.Ch4Config(protocol=ch4.ProtocolConfig(trials=trials * 2, trials_per_segment=trials, test_trials_per_task=0),
                         engine=ch4.EngineConfig(grouping=grouping, steps_per_iteration=steps_per_iteration,
                                                 step_kernel=step_kernel))


def time_segment(cfg: ch4.Ch4Config, rows: list[ch4.Replication]) -> dict:
    """Compile, run one warm-up segment, then time one training segment of these replications."""
    plan = ch4.build_plan(cfg, rows)
    figures, _ = time_training_segment(plan)
    # plan.engine: the resolved step kernel and grouping (and the kernel layouts), as in a run's manifest
    return {**figures, "steps_per_iteration": cfg.engine.steps_per_iteration, **plan.engine}


def bench_batch(batch: int, trials: int, grouping: str = "auto", steps_per_iteration: int = 1,
                step_kernel: str = "auto") -> dict:
    """A batch with the full sweep's condition mix (every 2520/B-th row of its table)."""
    cfg = bench_config(trials, grouping, steps_per_iteration, step_kernel)
    full = ch4.replication_table(cfg)
    idx = np.linspace(0, len(full) - 1, batch).round().astype(int) if batch < len(full) else np.arange(len(full))
    return time_segment(cfg, [full[i] for i in idx])


def add_arguments(p) -> None:
    add_common(p, "1,64,512,2520", 100, "trials per measured segment")
    add_engine_arguments(p)
    p.add_argument("--numpy-steps", type=int, default=20000, help="steps of the NumPy reference loop (default: %(default)s)")
    p.add_argument("--steps-per-iteration", type=int, default=1,
                   help="arm steps per while_loop iteration (default: %(default)s)")


def add_engine_arguments(p) -> None:
    """--grouping and --step-kernel (chapter-4 benches)."""
    p.add_argument("--grouping", choices=dispatch.GROUPINGS, default="auto",
                   help="one vmapped group, SAP/KB apart (width), one group per predictor family, or auto "
                        "(family on a CPU; width with the Pallas kernel, else single, on a GPU)")
    p.add_argument("--step-kernel", choices=dispatch.STEP_KERNELS, default="auto",
                   help="the training loop in XLA or as one Pallas kernel per group (auto: pallas on a GPU)")


def main(args) -> dict:
    batches = batch_sizes(args.batches)
    dev = device_description(jax.local_devices())
    print(f"device: {dev}", flush=True)
    empty = empty_loop_seconds()
    print(f"empty while_loop iteration: {empty * 1e6:.2f} µs", flush=True)
    ref = run_tp_pei(args.numpy_steps)
    print(f"NumPy loop, 1 replication (TP-PEI): {ref['steps_per_second']:,.0f} replication-steps/s", flush=True)
    results = []
    for b in batches:
        r = bench_batch(b, args.trials, args.grouping, args.steps_per_iteration, args.step_kernel)
        r["ratio_vs_numpy"] = r["replication_steps_per_second"] / ref["steps_per_second"]
        r["step_over_empty_loop"] = r["sequential_step_seconds"] / empty
        results.append(r)
        print(f"batch {r['batch']:5d}: {r['replication_steps_per_second']:>14,.0f} replication-steps/s | "
              f"sequential step {r['sequential_step_seconds'] * 1e6:8.1f} µs ({r['step_over_empty_loop']:.1f}× empty loop) | "
              f"compile {r['compile_seconds']:.1f} s | {r['ratio_vs_numpy']:,.1f}× NumPy"
              + (f" | kernel layouts {r['kernel_layouts']}" if "kernel_layouts" in r else ""), flush=True)
    out = {"device": dev, "jax": jax.__version__, "grouping": args.grouping, "step_kernel": args.step_kernel,
           "steps_per_iteration": args.steps_per_iteration, "empty_loop_seconds": empty,
           "numpy_reference": ref, "trials_per_segment": args.trials, "batches": results}
    write_json(args.out, out)
    return out

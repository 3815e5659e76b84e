"""`imjax bench scaling`: the chapter-4 sweep on one device, then sharded over all local devices.

The whole replication table of the full sweep (2,520 replications by default) for a fixed number
of trials (whole segments, each with its test), run twice in one process through the engine's
jax.sharding path: on the first device alone and over every local device. Prints and writes the
wall and loop times, the speed-up and scaling efficiency, the devices, and whether every metric
array of the two runs is identical (else the largest difference per metric).
"""

from __future__ import annotations

import os
import time

import jax
import numpy as np

from imjax import config as cfgmod
from imjax.bench import add_common, same_arrays, write_json
from imjax.bench.ch4 import add_engine_arguments
from imjax.engine import run
from imjax.engine.runner import device_description
from imjax.experiments import ch4


def sweep_slice_config(trials: int, grouping: str = "auto", base: ch4.Ch4Config | None = None,
                       step_kernel: str = "auto") -> ch4.Ch4Config:
    """The full sweep's table (or `base`'s) for `trials` trials, segments and tests as in the protocol;
    the engine's grouping and step kernel as given (auto: the Pallas kernel with width groups on a GPU)."""
    cfg = cfgmod.override(base if base is not None else ch4.Ch4Config(), "protocol.trials", trials)
    cfg = cfgmod.override(cfg, "engine.grouping", grouping)
    return cfgmod.override(cfg, "engine.step_kernel", step_kernel)


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict:
    """identical: every array equal; max_abs_difference per metric."""
    diff = {k: float(np.max(np.abs(a[k].astype(np.float64) - b[k].astype(np.float64)), initial=0.0)) for k in a}
    return {"identical": same_arrays(a, b),
            "max_abs_difference": diff}


def scaling(cfg: ch4.Ch4Config, devices=None) -> dict:
    devices = list(devices) if devices is not None else jax.local_devices()
    plan = ch4.build_plan(cfg)
    runs = {}
    metrics = {}
    for name, devs in (("one_device", devices[:1]), ("all_devices", devices)):
        t0 = time.perf_counter()
        r = run(plan, None, progress=False, devices=devs)
        wall = time.perf_counter() - t0
        metrics[name] = r.metrics
        runs[name] = {"devices": device_description(devs), "wall_seconds": wall,
                      "compile_seconds": r.manifest["compile_seconds"],
                      "loop_seconds": r.manifest["segment_loop_seconds_this_call"]}
        print(f"{name:12s} ({len(devs)} × {runs[name]['devices']['kinds']}): loop {runs[name]['loop_seconds']:.2f} s, "
              f"compile {runs[name]['compile_seconds']:.1f} s, wall {wall:.1f} s", flush=True)
    speedup = runs["one_device"]["loop_seconds"] / runs["all_devices"]["loop_seconds"]
    out = {"replications": plan.n_rows, "trials": cfg.protocol.trials, "segments": plan.n_segments,
           "engine": plan.engine, "runs": runs, "speedup": speedup,
           "efficiency": speedup / len(devices), **compare(metrics["one_device"], metrics["all_devices"])}
    print(f"speed-up {speedup:.2f}× on {len(devices)} devices (efficiency {out['efficiency']:.0%}); "
          f"arrays identical: {out['identical']}", flush=True)
    return out


def add_arguments(p) -> None:
    add_common(p, None, 100, "trials of the sweep slice (whole segments, each with its test)")
    add_engine_arguments(p)


def main(args) -> dict:
    os.environ["NCCL_NVLS_ENABLE"] = "0"  # never NVLink multicast on the shared hosts (before any NCCL init)
    devices = jax.local_devices()
    print(f"devices: {device_description(devices)}", flush=True)
    out = {"jax": jax.__version__, "xla_flags": os.environ.get("XLA_FLAGS", ""),
           **scaling(sweep_slice_config(args.trials, args.grouping, step_kernel=args.step_kernel), devices)}
    write_json(args.out, out)
    return out

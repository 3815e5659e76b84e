"""A/B of the chapter-4 Pallas kernel's layout options on the current device, one process: for each variant
(warps per narrow / wide program, W row chunk, experts in registers or memory), one timed 50-trial segment of
the narrow replications alone (TP, SP, TD, RND: 1,440 of the sweep), the wide ones alone (SAP, KB: 1,080) and
the whole sweep's 2,520 (the first variant only), after a warm-up segment (imjax.bench.segment_timing).
Usage: python scripts/bench_kernel_variants.py [TRIALS] [VARIANT ...], VARIANT = NARROW_WARPS,WIDE_WARPS,CHUNK,MEMORY[,REPS]
(e.g. 4,8,4096,0 = the defaults; REPS: replications per program, default 1). Prints µs per sequential step
and replication-steps/s; --out FILE for JSON."""

import json
import sys

import jax

from imjax.bench import ch4 as bench
from imjax.bench.segment_timing import time_training_segment
from imjax.experiments import ch4
from imjax.kernels import ch4_segment

args = [a for a in sys.argv[1:] if not a.startswith("--out=")]
out = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--out=")), None)
trials = int(args[0]) if args else 50
# the current layout, then the layouts that scripts/kernel_registers.py counts as holding 2-8× more programs per SM
variants = args[1:] or ["4,8,4096,0", "2,4,512,1", "1,2,512,1", "2,2,512,1", "1,4,512,1", "4,4,512,0", "2,8,4096,0",
                        "4,8,4096,0,4"]
cfg = bench.bench_config(trials, "width", 1, "pallas")
table = ch4.replication_table(cfg)
subsets = {"narrow": [r for r in table if ch4.CONDITIONS[r.condition].family not in ch4.WIDE_FAMILIES],
           "wide": [r for r in table if ch4.CONDITIONS[r.condition].family in ch4.WIDE_FAMILIES], "all": table}
print(f"device: {jax.devices()[0].device_kind}, {trials} trials per segment", flush=True)
results = []
for v in variants:
    nw, ww, chunk, memory, *reps = (int(x) for x in v.split(","))
    ch4_segment.NUM_WARPS.update(narrow=nw, wide=ww)
    ch4_segment.ROW_CHUNK, ch4_segment.EXPERTS_IN_MEMORY = chunk, bool(memory)
    ch4_segment.REPS_PER_PROGRAM = reps[0] if reps else 1
    for name, rows in subsets.items():
        if name == "all" and v != variants[0]:
            continue
        fig, _ = time_training_segment(ch4.build_plan(cfg, rows))
        results.append({"variant": v, "rows": name, **fig})
        print(f"{v:>12} {name:>6} ({len(rows):4d}): {fig['sequential_step_seconds'] * 1e6:7.1f} µs/step, "
              f"{fig['replication_steps_per_second']:>13,.0f} replication-steps/s, compile {fig['compile_seconds']:.1f} s",
              flush=True)
if out:
    with open(out, "w") as f:
        json.dump({"device": jax.devices()[0].device_kind, "trials": trials, "results": results}, f, indent=2)

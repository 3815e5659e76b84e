"""A/B of the chapter-4 Pallas kernel's layouts on the current device, one process: each VARIANT
(GROUP=WARPS,CHUNK,MEMORY[,REPS[,HISTORY]], ch4_segment.KernelLayout.parse) times one training segment of TRIALS
trials of that width group's replications of the sweep (narrow: TP, SP, TD, RND, 1,440; wide: SAP, KB,
1,080) after a warm-up segment (imjax.bench.segment_timing); then the whole sweep's 2,520 with the fastest
layout of each group and with the layouts in force. Prints µs per sequential step and replication-steps/s and
writes the JSON and the fastest layouts as it goes (printed as `best: narrow=...;wide=...`, the form of
IMJAX_CH4_KERNEL_LAYOUT).
Usage: python scripts/profiling/bench_kernel_variants.py [TRIALS] [VARIANT ...] [--out=FILE (JSON)] [--best=FILE (text)]"""

import json
import sys

import jax

from imjax.bench import ch4 as bench
from imjax.bench.segment_timing import time_training_segment
from imjax.experiments import ch4
from imjax.kernels import ch4_segment as K
from imjax.kernels import dispatch

args = [a for a in sys.argv[1:] if not a.startswith("--")]
opts = dict(a[2:].split("=", 1) for a in sys.argv[1:] if a.startswith("--"))
trials = int(args[0]) if args else 50
# the layouts in force, the same with the PEI history in registers, and the next fastest measured (H100, H200)
variants = args[1:] or [
    f"narrow={K.LAYOUT['narrow'].text()}", "narrow=1,4096,1,1,0", "narrow=2,4096,1,1,1",
    f"wide={K.LAYOUT['wide'].text()}", "wide=1,256,1,1,0", "wide=1,512,1,1,1", "wide=2,512,1,1,1"]
parsed = [K.parse_layouts(v) for v in variants]  # bad input fails here, before any compute
cfg = bench.bench_config(trials, "width", 1, "pallas")
table = ch4.replication_table(cfg)
rows_of = {"narrow": [r for r in table if ch4.CONDITIONS[r.condition].family not in dispatch.WIDE_FAMILIES],
           "wide": [r for r in table if ch4.CONDITIONS[r.condition].family in dispatch.WIDE_FAMILIES]}
defaults = dict(K.LAYOUT)
print(f"device: {jax.devices()[0].device_kind}, {trials} trials per segment; in force: {K.layouts_text()}", flush=True)
results = []


def timed(name, rows, layouts):
    K.LAYOUT.update(layouts)
    try:
        fig, _ = time_training_segment(ch4.build_plan(cfg, rows))
    except Exception as e:  # a layout the GPU's compiler refuses (e.g. out of shared memory) is reported, not fatal
        print(f"{name}: failed: {type(e).__name__}: {str(e)[:300]}", flush=True)
        return None
    finally:
        K.LAYOUT.update(defaults)
    print(f"{name:>24} ({len(rows):4d}): {fig['sequential_step_seconds'] * 1e6:7.1f} µs/step, "
          f"{fig['replication_steps_per_second']:>13,.0f} replication-steps/s, compile {fig['compile_seconds']:.1f} s",
          flush=True)
    results.append({"variant": name, "layouts": {g: v.text() for g, v in layouts.items()}, "batch": len(rows), **fig})
    return fig


def save(best_text=""):
    """Written after every timing, so a call cut off keeps what it measured."""
    if "out" in opts:
        with open(opts["out"], "w") as f:
            json.dump({"device": jax.devices()[0].device_kind, "jax": jax.__version__, "trials": trials,
                       "in_force": K.layouts_text(), "best": best_text, "results": results}, f, indent=2)
    if "best" in opts and best_text:
        with open(opts["best"], "w") as f:
            f.write(best_text + "\n")


best = {}
for v, layouts in zip(variants, parsed):
    (group, layout), = layouts.items()
    fig = timed(v, rows_of[group], layouts)
    if fig and (group not in best or fig["segment_seconds"] < best[group][1]):
        best[group] = (layout, fig["segment_seconds"])
    save()
best_layouts = {g: lay for g, (lay, _) in best.items()}
best_text = ";".join(f"{g}={lay.text()}" for g, lay in best_layouts.items())
print(f"best: {best_text}", flush=True)
save(best_text)
if best_layouts and best_layouts != {g: defaults[g] for g in best_layouts}:
    timed(f"all, {best_text}", table, best_layouts)
    save(best_text)
timed("all, in force", table, {})
save(best_text)

"""Where a training step's time goes on the GPU: one timed segment under JAX's profiler (CUPTI), read back with
jax.profiler.ProfileData: the kernels launched per loop iteration, each kind's share of the GPU's busy time, and
how much of the step the GPU is idle (launch gaps, the loop's predicate read on the host).

Usage: python scripts/profiling/step_timeline.py ch6 [SYSTEMS] [BATCH] [TRIALS] [MAX_STEPS] [SETTING] > FILE
       python scripts/profiling/step_timeline.py ch5 - [BATCH] [TRIALS] [MAX_STEPS] [SETTING]
SYSTEMS: comma-separated chapter-6 systems (default exp. 1's six); ch5: DS alone. SETTING: a row of the bench's
STEP_SETTINGS (default 0, the earlier XLA step; 5: the Pallas step kernel).
"""

import collections
import sys
import tempfile
import time
from pathlib import Path

import jax

from imjax.bench import ch5 as bench_ch5
from imjax.bench import ch6 as bench_ch6
from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch6


def plan_of(chapter: str, systems: str, batch: int, trials: int, max_steps: int, setting: int = 0):
    """The benches' training plan under their speed setting number `setting`: chapter 5's DS, or chapter-6 systems."""
    if chapter == "ch5":
        return bench_ch5.plan_of(batch, trials, max_steps, bench_ch5.STEP_SETTINGS[setting])
    names = tuple(systems.split(",")) if systems not in ("", "-") else ch6.Ch6Config().systems
    return bench_ch6.plan_of(names, batch, trials, max_steps, setting=bench_ch6.STEP_SETTINGS[setting])


def main(argv):
    chapter = argv[0]
    systems = argv[1] if len(argv) > 1 else "-"
    batch, trials, max_steps, setting = (int(a) for a in (argv[2:6] + ["60", "3", "800", "0"][len(argv[2:6]):]))
    runner = SegmentRunner(plan_of(chapter, systems, batch, trials, max_steps, setting))
    state = runner.initial_state()
    runner.compile(state)
    state, m = runner.segment(state, 0)
    jax.block_until_ready(m)
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            t0 = time.perf_counter()
            state, m = runner.segment(state, 1)
            jax.block_until_ready(m)
            wall = time.perf_counter() - t0
        (path,) = Path(d).rglob("*.xplane.pb")
        data = jax.profiler.ProfileData.from_file(str(path))
    iterations = int(runner.rows_of(m)["steps"].max())
    print(f"{chapter} {systems} setting {setting} batch {batch}: {iterations} loop iterations, "
          f"{wall * 1e6 / iterations:.1f} µs per iteration (wall, under the profiler)")
    for plane in data.planes:
        if not plane.name.startswith("/device:GPU"):
            continue
        events = [e for line in plane.lines if line.name.startswith("Stream") for e in line.events]
        if not events:
            continue
        span = max(e.end_ns for e in events) - min(e.start_ns for e in events)
        busy = sum(e.duration_ns for e in events)
        print(f"{plane.name}: {len(events)} kernels and copies, {len(events) / iterations:.1f} per iteration; "
              f"GPU busy {busy / span:.0%} of the segment's span; busy {busy / iterations / 1e3:.1f} µs per iteration, "
              f"span {span / iterations / 1e3:.1f} µs")
        by_name = collections.defaultdict(list)
        for e in events:
            by_name[e.name].append(e.duration_ns)
        rows = sorted(by_name.items(), key=lambda kv: -sum(kv[1]))
        print(f"{'per iteration':>14s} {'mean ns':>9s} {'share':>6s}  kernel")
        for name, d in rows[:60]:
            print(f"{len(d) / iterations:14.2f} {sum(d) / len(d):9.0f} {sum(d) / busy:6.1%}  {name[:110]}")


if __name__ == "__main__":
    main(sys.argv[1:])

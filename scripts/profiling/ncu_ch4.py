"""Run a short chapter-4 bench segment for Nsight Compute (`ncu`): one batch, few trials, no NumPy
reference. Usage: ncu --csv ... python scripts/profiling/ncu_ch4.py BATCH TRIALS [GROUPING]"""

import sys

from imjax.bench import ch4

batch, trials = int(sys.argv[1]), int(sys.argv[2])
grouping = sys.argv[3] if len(sys.argv) > 3 else "single"
r = ch4.bench_batch(batch, trials, grouping)
print(f"batch {batch}: {r['sequential_step_seconds'] * 1e6:.1f} us/step (under the profiler)")

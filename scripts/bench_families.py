"""Step cost of the chapter-4 loop per condition family at one batch size (diagnostic, not a test).

python scripts/bench_families.py [BATCH] [GROUPING]
"""
import sys

from imjax.bench.ch4 import bench_config, time_segment
from imjax.experiments import ch4

batch = int(sys.argv[1]) if len(sys.argv) > 1 else 2520
cfg = bench_config(50, sys.argv[2] if len(sys.argv) > 2 else "auto")
full = ch4.replication_table(cfg)
for cond in ("RND", "PEI-TP", "PEI-SP", "PEI-SAP", "PEI-KB", "ALL"):
    pool = [r for r in full if cond in ("ALL", r.condition)]
    rows = [pool[i % len(pool)]._replace(rep=i) for i in range(batch)]
    r = time_segment(cfg, rows)
    print(f"{cond:8s} batch {r['batch']}: {r['sequential_step_seconds'] * 1e6:8.1f} µs/step, "
          f"{r['replication_steps_per_second']:,.0f} replication-steps/s", flush=True)

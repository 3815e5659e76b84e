"""Per-family step cost of the chapter-4 loop at one batch size (diagnostic for docs/performance.md)."""
import sys
import time

import jax

from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch4

batch = int(sys.argv[1]) if len(sys.argv) > 1 else 2520
cfg = ch4.Ch4Config(protocol=ch4.ProtocolConfig(trials=100, trials_per_segment=50, test_trials_per_task=0))
full = ch4.replication_table(cfg)
for cond in ("RND", "PEI-TP", "PEI-SP", "PEI-SAP", "PEI-KB", "ALL"):
    rows = [r for r in full if cond in ("ALL", r.condition)]
    rows = [ch4.Replication(r.condition, r.lr_index, r.lr, i) for i, r in zip(range(batch), rows * (batch // len(rows) + 1))]
    runner = SegmentRunner(ch4.build_plan(cfg, rows))
    st = runner.initial_state()
    runner.compile(st)
    st, m = runner.segment(st, 0)
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    st, m = runner.segment(st, 1)
    jax.block_until_ready(m)
    dt = time.perf_counter() - t0
    steps = runner.rows_of(m)["steps"]
    print(f"{cond:8s} batch {len(rows)}: {dt / steps.max() * 1e6:7.1f} us/step, {steps.sum() / dt:,.0f} rep-steps/s",
          flush=True)

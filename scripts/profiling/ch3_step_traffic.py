"""Memory traffic of one chapter-3 training step (systems/dopamine.py, the XLA loop), counted on any device by
XLA's cost analysis of the compiled, vmapped `DopamineSystem.train_step`: bytes accessed per replication-step,
against the bytes of a replication's state (one read and one write of it is what a fused step would need at
least), and what the full run's sequential steps cost at the given memory bandwidth if nothing stays in
the GPU's L2 cache (a group's state, about 20 MB, fits in an H100's 50 MB, so the GPU may do better). Not a
timing, and the CPU's fusion is not the GPU's: a guide for whether the XLA loop or a fused kernel suits the
full run (docs/fused_segment_kernel.md).

Usage: python scripts/profiling/ch3_step_traffic.py [BATCH (default 64)] [GPU_TB_PER_S (default 3.35, H100 SXM)]
"""

import sys

import jax
import jax.numpy as jnp

from imjax.experiments import ch3
from imjax.experiments.runs import load_config
from imjax.systems import dopamine as d


def traffic(cfg: ch3.Ch3Config, setup: int, batch: int) -> dict:
    system = d.DopamineSystem(ch3.spec_of(cfg, setup), cfg.protocol.trials_per_segment)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape),
                          ch3.params_of(cfg, "intrinsic", cfg.reward_eat[0]))
    state = jax.vmap(system.init)(jax.random.split(jax.random.key(0), batch), params)
    cost = jax.jit(jax.vmap(system.train_step)).lower(state, params).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    state_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state)) / batch
    per_step = cost["bytes accessed"] / batch
    return {"setup": setup, "bytes_per_replication_step": per_step, "state_bytes_per_replication": state_bytes,
            "state_passes": per_step / state_bytes, "flops_per_replication_step": cost["flops"] / batch}


def main() -> None:
    batch = int(sys.argv[1]) if len(sys.argv) > 1 else 64
    tb_per_s = float(sys.argv[2]) if len(sys.argv) > 2 else 3.35
    cfg = load_config("configs/ch3_full.toml")
    table = ch3.replication_table(cfg)
    steps = cfg.protocol.trials * cfg.protocol.max_steps  # the sequential steps of one replication, at most
    total = 0.0
    for setup in cfg.setups:
        t = traffic(cfg, setup, batch)
        group = sum(r["setup"] == setup for r in table)
        floor = t["bytes_per_replication_step"] * group / (tb_per_s * 1e12)
        fused = 2 * t["state_bytes_per_replication"] * group / (tb_per_s * 1e12)
        total += floor
        print(f"set-up {setup}: {t['bytes_per_replication_step'] / 1e3:,.0f} kB accessed per replication-step, "
              f"state {t['state_bytes_per_replication'] / 1e3:,.0f} kB ({t['state_passes']:.1f} state passes), "
              f"{t['flops_per_replication_step'] / 1e3:,.0f} kFLOP; its {group} replications (state "
              f"{t['state_bytes_per_replication'] * group / 1e6:.0f} MB): {floor * 1e6:.0f} µs per step at {tb_per_s} "
              f"TB/s (one read and write of the state: {fused * 1e6:.0f} µs)")
    print(f"full run ({len(table)} replications, ≤ {steps:,} sequential steps each, the set-ups' groups one after "
          f"the other): {steps * total / 60:.0f} min of memory traffic, if none of it stays in the GPU's L2 cache")


if __name__ == "__main__":
    main()

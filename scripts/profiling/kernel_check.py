"""Kernel vs reference: WARM trials of the reference, then TRIALS more both ways; prints the state leaves that differ
(> 1e-4 or any integer) per condition.
Usage: [IMJAX_CH4_KERNEL_LAYOUT=...] python scripts/profiling/kernel_check.py WARM TRIALS
(the kernel layouts: ch4_segment.parse_layouts, e.g. "narrow=4,4096,0,4;wide=8,4096,0,4")."""
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from imjax.engine.segment import train_until_done
from imjax.experiments import ch4
from imjax.kernels import ch4_segment as K

print("kernel layouts", K.layouts_text())

warm, trials = int(sys.argv[1]), int(sys.argv[2])
cfg = ch4.Ch4Config(protocol=ch4.ProtocolConfig(trials=1000, trials_per_segment=500, test_trials_per_task=0),
                    engine=ch4.EngineConfig(grouping="width"))
full = ch4.replication_table(cfg)
rows = []
seen = set()
for r in full:
    if r.condition not in seen and (r.lr_index in (-1, 6)):
        seen.add(r.condition)
        rows.append(r)
plan = ch4.build_plan(cfg, rows)
state = plan.init_fn(*plan.init_args)
systems = ch4.group_systems(ch4.task_spec(cfg), cfg, [r.condition for r in rows], plan.groups)
for g, system in systems.items():
    st, inp = state[g], plan.inputs[g]
    def ref_train(st, n):
        st = st._replace(trials_done=jnp.zeros_like(st.trials_done))

        def step(c, n=n, system=system, inp=inp):
            return {"g": jax.vmap(system.train_step, in_axes=(0, 0, 0, None))(c["g"], inp.layout, inp.params, n)}
        return train_until_done({"g": st}, step, n)["g"]
    st = jax.jit(ref_train, static_argnums=1)(st, warm)
    st = st._replace(trials_done=jnp.zeros_like(st.trials_done))
    t0 = time.time()
    ref = jax.jit(ref_train, static_argnums=1)(st, trials)
    got = jax.jit(lambda s: K.train_segment(system, s, inp, trials))(st)
    jax.block_until_ready(got)
    print(g, "reference + kernel s", round(time.time() - t0, 1))
    names = [rows[i].condition for i in plan.groups[g]]
    lr, lg = jax.tree_util.tree_leaves_with_path(ref), jax.tree.leaves(got)
    for (path, a), b in zip(lr, lg):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == "f":
            err = np.abs(a - b).reshape(a.shape[0], -1).max(axis=1) if a.size else 0
            bad = [n for n, e in zip(names, np.atleast_1d(err)) if e > 1e-4]
        else:
            neq = (a != b).reshape(a.shape[0], -1).any(axis=1)
            bad = [n for n, e in zip(names, neq) if e]
        if bad:
            print("  DIFF", jax.tree_util.keystr(path), bad[:6], np.abs(a.astype(float) - b.astype(float)).max())
    print(g, "compared", len(lr), "leaves")

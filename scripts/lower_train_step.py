"""Try to lower the plain-JAX chapter-4 train_step inside a Pallas (Triton) kernel on this CPU machine and
print the first obstacle (see docs/fused_segment_kernel.md). Usage: PYTHONPATH=. python scripts/lower_train_step.py"""
import jax, jax.numpy as jnp, numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton
from imjax.experiments import ch4
import imjax.systems.predictor_families as pf; pf._ZERO = np.float32(0)
from tests.test_engine import SMALL
import dataclasses
cfg = dataclasses.replace(SMALL, conditions=("PEI-TP",), engine=ch4.EngineConfig(grouping="single"))
plan = ch4.build_plan(cfg)
from imjax.engine.runner import SegmentRunner
r = SegmentRunner(plan)
state = r.initial_state()["all"]
inputs = plan.inputs["all"]
g = list(plan.groups)[0]
from imjax.systems.coupled_arm import CoupledArmSystem, ArmTaskSpec
spec = ArmTaskSpec(n_tasks=8, max_steps=cfg.protocol.max_steps, pei_window=cfg.predictor.pei_window)
system = CoupledArmSystem(spec, ("tp",))
one = jax.tree.map(lambda a: a[0], state)
inp = jax.tree.map(lambda a: a[0], inputs)
leaves, treedef = jax.tree.flatten((one, inp))
print(len(leaves), "leaves", sorted({l.shape for l in leaves}, key=str)[:40])
def kernel(*refs):
    ins, outs = refs[:len(leaves)], refs[len(leaves):]
    st, ip = jax.tree.unflatten(treedef, [r[...] for r in ins])
    new = system.train_step(st, ip.layout, ip.params, 500)
    for o, v in zip(outs, jax.tree.leaves(new)):
        o[...] = v
out_shape = [jax.ShapeDtypeStruct(l.shape, l.dtype) for l in jax.tree.leaves(one)]
f = lambda *ls: pl.pallas_call(kernel, out_shape=out_shape, compiler_params=pltriton.CompilerParams(num_warps=4))(*ls)
try:
    jax.jit(f).trace(*leaves).lower(lowering_platforms=("cuda",))
    print("LOWERED")
except Exception as e:
    print("FAILED:", type(e).__name__, str(e)[:1500])

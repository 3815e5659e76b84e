"""Lower the plain-JAX chapter-4 train_step (TP family) inside a Pallas Triton kernel on this CPU machine
and print the first obstacle (see docs/fused_segment_kernel.md).
Usage: PYTHONPATH=. python scripts/lower_train_step.py"""

import dataclasses

import jax
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

import imjax.systems.predictor_families as pf
from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch4
from imjax.systems.coupled_arm import ArmTaskSpec, CoupledArmSystem
from tests.test_engine import SMALL

pf._ZERO = np.float32(0)  # obstacle 1: a module-level jnp constant would be captured by the kernel


def main() -> None:
    cfg = dataclasses.replace(SMALL, conditions=("PEI-TP",), engine=ch4.EngineConfig(grouping="single"))
    plan = ch4.build_plan(cfg)
    state = SegmentRunner(plan).initial_state()["all"]
    spec = ArmTaskSpec(n_tasks=8, max_steps=cfg.protocol.max_steps, pei_window=cfg.predictor.pei_window)
    system = CoupledArmSystem(spec, ("tp",))
    one = jax.tree.map(lambda a: a[0], (state, plan.inputs["all"]))
    leaves, treedef = jax.tree.flatten(one)
    print(len(leaves), "leaves, shapes", sorted({x.shape for x in leaves}, key=str))
    out_shape = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in jax.tree.leaves(one[0])]

    def kernel(*refs):
        ins, outs = refs[:len(leaves)], refs[len(leaves):]
        st, inputs = jax.tree.unflatten(treedef, [r[...] for r in ins])
        for o, v in zip(outs, jax.tree.leaves(system.train_step(st, inputs.layout, inputs.params, 500))):
            o[...] = v

    def step(*xs):
        return pl.pallas_call(kernel, out_shape=out_shape, compiler_params=pltriton.CompilerParams(num_warps=4))(*xs)

    try:
        jax.jit(step).trace(*leaves).lower(lowering_platforms=("cuda",))
        print("lowered")
    except Exception as e:  # noqa: BLE001 - the point is to print what the lowering refuses
        print("obstacle:", type(e).__name__, str(e)[:1500])


if __name__ == "__main__":
    main()

# The chapter-5 dynamic backend's mjx.step under other solver settings (issue 43, point 4): µs per mjx.step at
# batch 1 and the qpos difference from MuJoCo C after the same steps. Run: python3 scripts/profiling/mjx_dynamic_settings.py
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from imjax.robots import icub_arms


def timed(m, label, steps=200):
    """µs per mjx.step of model m (a jitted fori_loop of `steps` steps) and its qpos against MuJoCo C's."""
    mx = mjx.put_model(m)
    d = mjx.make_data(mx).replace(ctrl=jnp.full((m.nu,), 0.5))
    f = jax.jit(lambda d: jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mx, x), d))
    jax.block_until_ready(f(d))
    t = time.perf_counter()
    out = jax.block_until_ready(f(d))
    s = (time.perf_counter() - t) / steps
    md = mujoco.MjData(m)
    md.ctrl[:] = 0.5
    for _ in range(steps):
        mujoco.mj_step(m, md)
    diff = np.abs(np.asarray(out.qpos) - md.qpos).max()
    print(f"{label:40s} {s * 1e6:8.1f} µs per mjx.step; qpos after {steps} steps vs MuJoCo C: {diff:.2e}", flush=True)


def main():
    timed(icub_arms.load_model(fuse_static=True), "as committed (Newton, 100 it, ls 50)")
    m = icub_arms.load_model(fuse_static=True)
    m.opt.iterations = 4
    m.opt.ls_iterations = 8
    timed(m, "iterations 4, ls_iterations 8")
    m = icub_arms.load_model(fuse_static=True)
    m.opt.iterations = 1
    m.opt.ls_iterations = 4
    timed(m, "iterations 1, ls_iterations 4")
    m = icub_arms.load_model(fuse_static=True)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    timed(m, "joint limits off in the solver")
    m = icub_arms.load_model(fuse_static=True)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    timed(m, "all constraints off")


if __name__ == "__main__":
    main()

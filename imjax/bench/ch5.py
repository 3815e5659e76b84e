"""`imjax bench ch5`: control steps per second of the chapter-5 world and training loop (models.md §4).

- world alone, batched with MJX: kinematic backend (velocity response + mjx.kinematics + touch) and
  dynamic backend (mjx.step substeps with the velocity actuators), at each batch size: B control
  steps per iteration of a jitted fori_loop;
- the same world stepped by MuJoCo's C library: ``mujoco.rollout`` (dynamic, batch of B, threads)
  and a Python loop of ``mj_kinematics`` (kinematic, one replication), for the ratios;
- the dynamic backend also with its joint limits out of mjx.step's solver (world.dynamic_limits = "clip"),
  against mujoco.rollout of the model as compiled;
- the whole DS training loop (train step with learning and auto-reset) at each batch size under each speed
  setting of STEP_SETTINGS: replication-steps/s over one timed segment, the sequential step and its ratio to
  the empty while_loop iteration and to the earlier XLA step timed in the same call, whether its arrays are
  the earlier step's, compile time, mean steps per trial.
"""

from __future__ import annotations

import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from imjax.bench import (
    add_common,
    add_settings_argument,
    batch_sizes,
    chosen_settings,
    module_flags,
    time_settings,
    write_json,
)
from imjax.bench.segment_timing import empty_loop_seconds, time_training_segment
from imjax.engine.runner import device_description
from imjax.envs import icub_reach
from imjax.experiments import ch5
from imjax.kernels import ch5_step
from imjax.systems import icub_goal_expert as ge


def _timed(fn, *args):
    out = fn(*args)
    jax.block_until_ready(out)
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return time.perf_counter() - t0


def world_steps_per_second(world: icub_reach.ICubReach, batch: int, steps: int) -> dict:
    """MJX world alone: `steps` sequential control steps of `batch` replications (right arm commanded)."""
    q0 = jnp.tile((world.lo + world.hi) / 2.0, (batch, 1))
    state = icub_reach.ArmsState(q0, jnp.zeros_like(q0))
    command = jax.random.uniform(jax.random.key(0), (batch, 4))

    @jax.jit
    def loop(s, c):
        def body(_, carry):
            s, hits = carry
            s = jax.vmap(world.step, in_axes=(0, None, 0))(s, icub_reach.RIGHT, c)
            return s, hits + jnp.sum(jax.vmap(world.touching)(s.q))
        return jax.lax.fori_loop(0, steps, body, (s, jnp.zeros((), jnp.int32)))

    t0 = time.perf_counter()
    jax.block_until_ready(loop(state, command))
    compile_s = time.perf_counter() - t0
    seconds = _timed(loop, state, command)
    return {"batch": batch, "steps": steps, "seconds": seconds, "compile_seconds": compile_s,
            "control_steps_per_second": batch * steps / seconds, "sequential_step_seconds": seconds / steps}


def mujoco_rollout_steps_per_second(model: mujoco.MjModel, batch: int, control_steps: int, substeps: int) -> dict:
    """MuJoCo C, dynamic: mujoco.rollout of `batch` trajectories (threaded), substeps per control step."""
    data = [mujoco.MjData(model) for _ in range(os.cpu_count() or 1)]
    d0 = mujoco.MjData(model)
    d0.qpos[:] = (model.jnt_range[:, 0] + model.jnt_range[:, 1]) / 2
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.zeros((batch, mujoco.mj_stateSize(model, spec)))
    state = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d0, state, spec)
    init[:] = state
    ctrl = np.random.default_rng(0).uniform(-1, 1, (batch, control_steps * substeps, model.nu))
    rollout.rollout(model, data, init, ctrl[:, :substeps])  # warm-up: every trajectory, one control step
    t0 = time.perf_counter()
    rollout.rollout(model, data, init, ctrl)
    seconds = time.perf_counter() - t0
    return {"batch": batch, "control_steps": control_steps, "substeps": substeps, "threads": len(data),
            "seconds": seconds, "control_steps_per_second": batch * control_steps / seconds}


def mujoco_kinematic_loop_steps_per_second(world: icub_reach.ICubReach, steps: int) -> dict:
    """MuJoCo C, kinematic backend written as a Python loop over one replication."""
    m = world.mj_model
    d = mujoco.MjData(m)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    q, v = (lo + hi) / 2, np.zeros(m.nq)
    p = world.params
    spheres = np.asarray(p.sphere_centres)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    hits = 0
    for _ in range(steps):
        v_cmd = np.zeros(m.nq)
        v_cmd[:4] = (2 * rng.uniform(size=4) - 1) * p.max_velocity
        v = v + (p.dt / p.tau_v) * (v_cmd - v)
        q_free = q + v * p.dt
        q = np.clip(q_free, lo, hi)
        v = np.where(q == q_free, v, 0.0)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        hits += int((np.linalg.norm(d.site_xpos[:, None] - spheres[None], axis=-1) < p.sphere_radius).sum())
    seconds = time.perf_counter() - t0
    return {"steps": steps, "seconds": seconds, "control_steps_per_second": steps / seconds}


# (label, world.kinematics, icub_goal_expert.TRIAL_END_SKIP, engine.steps_per_iteration, ch5_step.STEP_KERNEL,
# ch5_step.RANDOMS): the earlier XLA step first (MJX's fingertips, no skip, one step per loop iteration: the GPU's
# step before issue 43), then the speed settings
STEP_SETTINGS = (("earlier XLA step", "mjx", False, 1, "xla", "kernel"), ("trial-end skip", "mjx", True, 1, "xla", "kernel"),
                 ("trial-end skip, 2 steps per iteration", "mjx", True, 2, "xla", "kernel"),
                 ("closed-form kinematics", "closed_form", False, 1, "xla", "kernel"),
                 ("2 steps per iteration", "mjx", False, 2, "xla", "kernel"),
                 ("Pallas step kernel", "mjx", False, 1, "pallas", "kernel"),
                 ("Pallas step kernel, 4 steps per iteration", "mjx", False, 4, "pallas", "kernel"),
                 ("Pallas step kernel, closed-form kinematics", "closed_form", False, 1, "pallas", "kernel"),
                 ("Pallas step kernel, closed form, 4 steps/iteration", "closed_form", False, 4, "pallas", "kernel"),
                 ("Pallas step kernel, random numbers drawn by XLA", "mjx", False, 1, "pallas", "xla"))


def plan_of(batch: int, trials: int, max_steps: int, setting: tuple = STEP_SETTINGS[0]):
    """The plan of DS's training at `batch` replications: segments of `trials` trials of at most max_steps steps, no
    test, under the speed `setting` (a row of STEP_SETTINGS)."""
    _, kinematics, trial_end_skip, steps_per_iteration, step_kernel, randoms = setting
    cfg = ch5.Ch5Config(systems=("DS",), replications=batch,
                        protocol=ch5.Ch5Protocol(trials=2 * trials, trials_per_segment=trials, test_trials_per_goal=0,
                                                 max_steps=max_steps),
                        world=ch5.Ch5World(kinematics=kinematics),
                        engine=ch5.Ch5Engine(steps_per_iteration=steps_per_iteration))
    # read when the system and its trainer are built
    with module_flags((ge, "TRIAL_END_SKIP", trial_end_skip), (ch5_step, "STEP_KERNEL", step_kernel),
                      (ch5_step, "RANDOMS", randoms)):
        return ch5.build_plan(cfg)


def training_loop(batch: int, trials: int, max_steps: int, setting: tuple = STEP_SETTINGS[0]) -> tuple[dict, dict]:
    """DS training: one warm-up and one timed segment of plan_of's: (figures, the timed segment's metrics by row)."""
    figures, rows = time_training_segment(plan_of(batch, trials, max_steps, setting))
    return {**figures, "setting": setting[0], "kinematics": setting[1], "trials_per_segment": trials,
            "max_steps": max_steps, "mean_steps_per_trial": float(rows["trial_steps"].mean())}, rows


def add_arguments(p) -> None:
    add_common(p, "1,64,512,2048", 100, "trials of the timed DS training segment")
    p.add_argument("--world-steps", type=int, default=2000,
                   help="control steps of the world-only loops (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=800, help="time-out of the timed training trials (default: %(default)s)")
    p.add_argument("--dynamic-batches", default=None,
                   help="batch sizes of the dynamic-backend world (default: --batches; on a 2-core CPU the dynamic world "
                        "at 2,048 takes over 10 minutes)")
    add_settings_argument(p, STEP_SETTINGS)


def main(args) -> dict:
    batches = batch_sizes(args.batches)
    dev = device_description(jax.local_devices())
    print(f"device: {dev}", flush=True)
    kin = icub_reach.ICubReach()
    closed = icub_reach.ICubReach(icub_reach.WorldParams(kinematics="closed_form"), model=kin.mj_model)
    dyn = icub_reach.ICubReach(icub_reach.WorldParams(backend="dynamic"), model=kin.mj_model)
    dyn_clip = icub_reach.ICubReach(icub_reach.WorldParams(backend="dynamic", dynamic_limits="clip"), model=kin.mj_model)
    floor = empty_loop_seconds()
    print(f"empty while_loop iteration: {floor * 1e6:.2f} µs", flush=True)
    out = {"device": dev, "jax": jax.__version__, "mujoco": mujoco.__version__, "empty_loop_iteration_seconds": floor,
           "world": [], "training": []}
    ref_kin = mujoco_kinematic_loop_steps_per_second(kin, args.world_steps)
    print(f"MuJoCo C, kinematic backend, Python loop (1 replication): {ref_kin['control_steps_per_second']:,.0f} "
          "control steps/s", flush=True)
    out["mujoco_kinematic_python_loop"] = ref_kin
    out["mujoco_rollout"] = []
    for b in batches:
        # at least 20 control steps: with one, the threads' start weighs in the rate (it did in the calls before 2026-12-25)
        r = mujoco_rollout_steps_per_second(kin.mj_model, b, max(20, args.world_steps // max(b, 1) // 4), dyn.substeps)
        out["mujoco_rollout"].append(r)
        print(f"MuJoCo C, dynamic, mujoco.rollout batch {b:5d} ({r['threads']} threads): "
              f"{r['control_steps_per_second']:,.0f} control steps/s", flush=True)
    dynamic_batches = batches if args.dynamic_batches is None else batch_sizes(args.dynamic_batches)
    for b in batches:
        mjx_step = None
        for name, world in (("kinematic", kin), ("closed-form", closed), ("dynamic", dyn), ("dynamic, clip", dyn_clip)):
            dynamic = name.startswith("dynamic")
            if dynamic and b not in dynamic_batches:
                continue
            r = world_steps_per_second(world, b, args.world_steps if not dynamic else max(1, args.world_steps // 10))
            r["backend"] = name
            r["sequential_step_vs_empty_loop"] = r["sequential_step_seconds"] / floor
            mjx_step = mjx_step or r["sequential_step_seconds"]  # the kinematic backend's, with mjx.kinematics
            r["ratio_step_vs_mjx_kinematic_step"] = r["sequential_step_seconds"] / mjx_step
            r["ratio_vs_mujoco_kinematic_loop"] = r["control_steps_per_second"] / ref_kin["control_steps_per_second"]
            rollout_b = next(x for x in out["mujoco_rollout"] if x["batch"] == b)
            r["ratio_vs_mujoco_rollout"] = r["control_steps_per_second"] / rollout_b["control_steps_per_second"]
            out["world"].append(r)
            print(f"MJX world, {name:13s} batch {b:5d}: {r['control_steps_per_second']:>13,.0f} control steps/s | "
                  f"sequential step {r['sequential_step_seconds'] * 1e6:8.1f} µs ({r['sequential_step_vs_empty_loop']:.1f}× "
                  f"the empty loop, {r['ratio_step_vs_mjx_kinematic_step']:.2f}× the MJX kinematic step) | "
                  f"compile {r['compile_seconds']:.1f} s | "
                  f"{r['ratio_vs_mujoco_kinematic_loop']:,.1f}× MuJoCo kinematic loop, "
                  f"{r['ratio_vs_mujoco_rollout']:,.2f}× mujoco.rollout", flush=True)
    settings = chosen_settings(args.settings, STEP_SETTINGS)
    for b in batches:
        timed, _ = time_settings("DS", b, settings, lambda st, b=b: training_loop(b, args.trials, args.max_steps, st),
                                 floor)
        for r in timed:
            r["ratio_vs_mujoco_kinematic_loop"] = r["replication_steps_per_second"] / ref_kin["control_steps_per_second"]
        out["training"].extend(timed)
    write_json(args.out, out)
    return out

"""`imjax bench ch6`: the chapter-6 training loop (models.md §5) against chapter 5's DS, in one call.

- level 1 alone (systems/grail.EventGoals.step: the touch's lighting, the event map, goal matching and
  goal formation) at each batch size: B steps per iteration of a jitted fori_loop, every step an event
  (the costly case), µs per sequential step;
- the DS and GRAIL training loops on the chapter-6 world (a touch of any sphere ends a trial) and exp. 1's six
  systems (batch // 6 replications each) as the run's one group, at each batch size and under each speed
  setting of STEP_SETTINGS: replication-steps/s over one timed segment, the sequential step and its ratio to the
  empty while_loop iteration (the loop floor) and to the earlier XLA step (every skip off, one step per loop
  iteration: the GPU's step before issue 43) timed in the same call, and whether its arrays are the earlier
  step's (the skips give the same arrays; an unrolled body or the Pallas step kernel may round otherwise); GRAIL
  with the closed-form kinematics (robots/icub_fk.py) against its MJX step;
- with --from-run DIR: instead of the above, steps of a chapter-6 run's group from its checkpoint (the state a
  long run is in: trained weights, its rates of events and trial ends), with the CPU's speed settings as the
  runs use them and each turned off (grail.QUIET_STEP_SKIP, rbf.ONE_HOT_OUTER_PRODUCT), the same arrays
  every way (checked).
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from imjax.bench import (
    add_common,
    add_settings_argument,
    batch_sizes,
    chosen_settings,
    module_flags,
    same_arrays,
    time_settings,
    training_text,
    write_json,
)
from imjax.bench.segment_timing import empty_loop_seconds, time_training_segment
from imjax.core import rbf
from imjax.engine import segment
from imjax.engine.runner import (
    CHECKPOINT,
    RunDirectoryError,
    SegmentRunner,
    config_fingerprint,
    device_description,
    load_checkpoint,
)
from imjax.experiments import ch5, ch6, registry, runs
from imjax.kernels import ch5_step
from imjax.systems import grail
from imjax.systems import icub_goal_expert as ge

EXP1_SYSTEMS = ch6.Ch6Config().systems  # exp. 1's six (§5.5)


def level1_step_seconds(goals: grail.EventGoals, batch: int, steps: int) -> dict:
    """`steps` sequential EventGoals steps of `batch` replications, each touching a sphere (an event)."""
    memory = jax.vmap(lambda k: goals.init(k, grail.N))(jax.random.split(jax.random.key(0), batch))
    n = goals.n_spheres

    @jax.jit
    def loop(mem):
        def body(i, carry):
            mem, hits = carry
            touches = jnp.zeros((2, n), bool).at[0, i % n].set(True)
            achieved, _, mem, _ = jax.vmap(goals.step, in_axes=(0, None, None, None, 0, None))(
                mem, touches, 0, i % grail.N, jax.random.split(jax.random.fold_in(jax.random.key(1), i), batch),
                jnp.array(True))
            return mem, hits + jnp.sum(achieved)
        return jax.lax.fori_loop(0, steps, body, (mem, jnp.zeros((), jnp.int32)))

    t0 = time.perf_counter()
    jax.block_until_ready(loop(memory))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(loop(memory))
    seconds = time.perf_counter() - t0
    return {"batch": batch, "steps": steps, "seconds": seconds, "compile_seconds": compile_s,
            "sequential_step_seconds": seconds / steps, "replication_steps_per_second": batch * steps / seconds}


# (label, world.kinematics, icub_goal_expert.TRIAL_END_SKIP, grail.QUIET_STEP_SKIP, engine.steps_per_iteration,
# ch5_step.STEP_KERNEL, ch5_step.RANDOMS): the earlier XLA step first (MJX's fingertips, every skip off, one step
# per loop iteration: the GPU's step before issue 43), then the speed settings
STEP_SETTINGS = (("earlier XLA step", "mjx", False, False, 1, "xla", "kernel"),
                 ("trial-end skip", "mjx", True, False, 1, "xla", "kernel"),
                 ("trial-end + quiet-step skips", "mjx", True, True, 1, "xla", "kernel"),
                 ("trial-end skip, 2 steps per iteration", "mjx", True, False, 2, "xla", "kernel"),
                 ("2 steps per iteration", "mjx", False, False, 2, "xla", "kernel"),
                 ("Pallas step kernel", "mjx", False, False, 1, "pallas", "kernel"),
                 ("Pallas step kernel, 4 steps per iteration", "mjx", False, False, 4, "pallas", "kernel"),
                 ("Pallas step kernel, closed-form kinematics", "closed_form", False, False, 1, "pallas", "kernel"),
                 ("Pallas step kernel, closed form, 4 steps/iteration", "closed_form", False, False, 4, "pallas", "kernel"),
                 ("Pallas step kernel, random numbers drawn by XLA", "mjx", False, False, 1, "pallas", "xla"))


def plan_of(system: str | tuple[str, ...], batch: int, trials: int, max_steps: int, kinematics: str | None = None,
            setting: tuple = STEP_SETTINGS[0]):
    """The plan of one system's training, or of several (batch // len(systems) replications each, one group:
    experiments/ch6.py): segments of `trials` trials of at most max_steps steps, no test, under the speed `setting`
    (a row of STEP_SETTINGS), the fingertips from `kinematics` (world.kinematics; None: the setting's)."""
    systems = (system,) if isinstance(system, str) else system
    _, setting_kinematics, trial_end_skip, quiet_step_skip, steps_per_iteration, step_kernel, randoms = setting
    cfg = ch6.Ch6Config(systems=systems, replications=max(batch // len(systems), 1),
                        protocol=ch5.Ch5Protocol(trials=2 * trials, trials_per_segment=trials, test_trials_per_goal=0,
                                                 max_steps=max_steps),
                        world=ch6.Ch6World(kinematics=kinematics or setting_kinematics),
                        engine=ch5.Ch5Engine(steps_per_iteration=steps_per_iteration))
    with module_flags((ge, "TRIAL_END_SKIP", trial_end_skip), (grail, "QUIET_STEP_SKIP", quiet_step_skip),
                      (ch5_step, "STEP_KERNEL", step_kernel), (ch5_step, "RANDOMS", randoms)):
        return ch6.build_plan(cfg)  # the flags are read when the system and its trainer are built


def training_loop(system: str | tuple[str, ...], batch: int, trials: int, max_steps: int,
                  kinematics: str | None = None, setting: tuple = STEP_SETTINGS[0]) -> tuple[dict, dict]:
    """One warm-up and one timed segment of plan_of's: (figures, the timed segment's metrics by row)."""
    systems = (system,) if isinstance(system, str) else system
    figures, rows = time_training_segment(plan_of(systems, batch, trials, max_steps, kinematics, setting))
    return {**figures, "system": "+".join(systems), "setting": setting[0], "kinematics": kinematics or setting[1],
            "trials_per_segment": trials, "max_steps": max_steps,
            "mean_steps_per_trial": float(rows["trial_steps"].mean())}, rows


# (label, grail.QUIET_STEP_SKIP, rbf.ONE_HOT_OUTER_PRODUCT): the runs' CPU settings, then each turned off
RUN_STATE_SETTINGS = (("both on (the CPU default)", True, True), ("RBF outer product by broadcast", True, False),
                      ("level 1 for every replication", False, True), ("both off", False, False))


def run_state_steps(run_dir: Path, steps: int) -> dict:
    """`steps` training steps of the group of the chapter-6 run in run_dir, from its checkpoint, under each of
    RUN_STATE_SETTINGS: µs per sequential step, the ratio to the first setting, the same arrays (checked)."""
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise SystemExit(f"--from-run: {path} does not exist (a run's directory with a checkpoint is needed)")
    cfg = registry.load_config(run_dir / "config.toml")
    if not isinstance(cfg, ch6.Ch6Config):
        raise SystemExit(f"--from-run: {run_dir} is not a chapter-6 run")
    plan = ch6.build_plan(cfg)
    runner = SegmentRunner(plan)
    try:
        state, _, segments_done, _ = load_checkpoint(path, jax.eval_shape(runner.initial_state),
                                                     config_fingerprint(plan, runs.config_text(cfg)))
    except RunDirectoryError as e:
        raise SystemExit(f"--from-run: {e}") from None
    (group_name,) = state
    out = {"run": str(run_dir), "segments_done": segments_done, "steps": steps,
           "batch": int(state[group_name].trials_done.shape[0]), "settings": []}
    final = None
    for label, quiet_skip, one_hot in RUN_STATE_SETTINGS:
        # read at build and trace time
        with module_flags((grail, "QUIET_STEP_SKIP", quiet_skip), (rbf, "ONE_HOT_OUTER_PRODUCT", one_hot)):
            group = ch6.build_group(cfg)

            @jax.jit
            def loop(st, inputs):
                st = segment.reset_block(group, st)
                return jax.lax.fori_loop(0, steps, lambda i, s: segment.train_group_step(
                    group, s, inputs, cfg.protocol.trials_per_segment), st)

            t0 = time.perf_counter()
            compiled = loop.lower(state[group_name], runner.inputs[group_name]).compile()
            compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        end = jax.block_until_ready(compiled(state[group_name], runner.inputs[group_name]))
        seconds = time.perf_counter() - t0
        arrays = [np.asarray(x) for x in jax.tree.leaves(end)]
        final = arrays if final is None else final
        r = {"setting": label, "seconds": seconds, "compile_seconds": compile_s,
             "sequential_step_seconds": seconds / steps, "trial_ends": int(np.asarray(end.trials_done).sum()),
             "events": int(np.asarray(end.block.record["lit"]).sum()),
             "same_arrays_as_the_runs": all(np.array_equal(a, b) for a, b in zip(arrays, final))}
        r["ratio_step_vs_the_runs"] = r["sequential_step_seconds"] / (out["settings"] or [r])[0]["sequential_step_seconds"]
        out["settings"].append(r)
        print(f"{label:32s}: sequential step {r['sequential_step_seconds'] * 1e6:8.1f} µs "
              f"({r['ratio_step_vs_the_runs']:.2f}× the runs' settings) | compile {compile_s:.1f} s | "
              f"{r['trial_ends']} trial ends, {r['events']} events | same arrays: {r['same_arrays_as_the_runs']}",
              flush=True)
    return out


def add_arguments(p) -> None:
    add_common(p, "1,64,512", 50, "trials of each timed training segment")
    p.add_argument("--level1-steps", type=int, default=500, help="steps of the level-1 loop (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=800, help="time-out of the timed training trials (default: %(default)s)")
    p.add_argument("--from-run", type=Path, default=None,
                   help="a chapter-6 run's directory: time --steps steps of its group from its checkpoint instead")
    p.add_argument("--steps", type=int, default=2000, help="steps timed with --from-run (default: %(default)s)")
    p.add_argument("--systems", default="DS,GRAIL,exp1",
                   help="what to time: DS, GRAIL, exp1 (its six systems as one group) (default: %(default)s)")
    add_settings_argument(p, STEP_SETTINGS)
    p.add_argument("--no-closed-form", dest="closed_form", action="store_false",
                   help="skip GRAIL with the closed-form kinematics")


def main(args) -> dict:
    batches = batch_sizes(args.batches)
    dev = device_description(jax.local_devices())
    print(f"device: {dev}", flush=True)
    if args.from_run is not None:
        out = {"device": dev, "jax": jax.__version__, "from_run": run_state_steps(args.from_run, args.steps)}
        write_json(args.out, out)
        return out
    unknown = set(args.systems.split(",")) - {"DS", "GRAIL", "exp1"}
    if unknown:
        raise SystemExit(f"--systems: {sorted(unknown)} unknown (DS, GRAIL, exp1)")
    settings = chosen_settings(args.settings, STEP_SETTINGS)
    cfg = ch6.Ch6Config()
    goals = grail.EventGoals(ch6.event_maps(cfg), cfg.world.schedule())
    floor = empty_loop_seconds()
    out = {"device": dev, "jax": jax.__version__, "empty_loop_iteration_seconds": floor, "level1": [], "training": []}
    print(f"empty while_loop iteration: {floor * 1e9:.0f} ns", flush=True)
    for b in batches:
        r = level1_step_seconds(goals, b, args.level1_steps)
        out["level1"].append(r)
        print(f"level 1 (lighting, event map, matching, formation) batch {b:5d}: sequential step "
              f"{r['sequential_step_seconds'] * 1e6:8.1f} µs | {r['replication_steps_per_second']:>12,.0f} "
              f"replication-steps/s | compile {r['compile_seconds']:.1f} s", flush=True)
    for b in batches:
        systems = [(n, EXP1_SYSTEMS if n == "exp1" else n) for n in args.systems.split(",")
                   if n != "exp1" or b >= len(EXP1_SYSTEMS)]
        for name, system in systems:
            timed, earlier_rows = time_settings(
                name, b, settings, lambda st, system=system: training_loop(system, b, args.trials, args.max_steps,
                                                                           setting=st), floor)
            out["training"].extend(timed)
            if name == "GRAIL" and args.closed_form:  # the closed-form fingertips (robots/icub_fk.py), earlier step
                closed, closed_rows = training_loop(system, b, args.trials, args.max_steps, kinematics="closed_form")
                closed["sequential_step_vs_empty_loop"] = closed["sequential_step_seconds"] / floor
                closed["ratio_step_vs_earlier_xla_step"] = (closed["sequential_step_seconds"]
                                                            / timed[0]["sequential_step_seconds"])
                closed["same_trial_outcomes_as_mjx"] = same_arrays(
                    {k: v for k, v in earlier_rows.items() if k.startswith("trial_")},
                    {k: v for k, v in closed_rows.items() if k.startswith("trial_")})
                out["training"].append(closed)
                print(f"{'GRAIL':5s} {'closed-form kinematics, earlier step':38s} batch {b:5d}: " + training_text(
                    closed, f"{closed['ratio_step_vs_earlier_xla_step']:.2f}× the MJX step, same trial outcomes: "
                            f"{closed['same_trial_outcomes_as_mjx']}"), flush=True)
    write_json(args.out, out)
    return out

"""Chapter 5's step kernel (imjax/kernels/ch5_step.py) against the XLA engine: the same runs (integers equal,
floats to 1e-5) in interpret mode on the CPU for DS and CS; per-replication spheres (the calibration's) reach its
touches; both kernels lower for the GPU with Pallas' Triton backend; what it cannot run is refused with the
reason, before any compute."""

import jax
import numpy as np
import pytest

from imjax.bench import module_flags
from imjax.config import ConfigError
from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch5, ch5_calibration, ch6
from imjax.kernels import ch5_step, icub_lanes
from imjax.systems import icub_goal_expert as ge

from .test_kernels import _gpu_module_text


class _OtherGoals(ge.TouchGoals):
    """Goals the kernel does not know (a subclass: its step may differ from TouchGoals')."""


def _ch5_config(steps_per_iteration=1, **world):
    return ch5.Ch5Config(replications=2, protocol=ch5.Ch5Protocol(trials=8, trials_per_segment=4, test_trials_per_goal=0,
                                                                 max_steps=120),
                         world=ch5.Ch5World(**world), engine=ch5.Ch5Engine(steps_per_iteration=steps_per_iteration))


def _calibration_config():
    return ch5_calibration.Ch5CalibrationConfig(replications=1, max_trials=5, block_trials=5, x=(-0.30,), y=(-0.10, 0.10),
                                                z=(0.22,), reach_samples=200, protocol=ch5.Ch5Protocol(max_steps=80))


def _plans(build, cfg, randoms="xla"):
    """(XLA plan, kernel plan) of one config; randoms: where the kernel's random numbers are drawn (ch5_step.RANDOMS)."""
    with module_flags((ch5_step, "STEP_KERNEL", "xla")):
        xla = build(cfg)
    with module_flags((ch5_step, "STEP_KERNEL", "pallas"), (ch5_step, "RANDOMS", randoms)):
        return xla, build(cfg)


def _run(plan, segments, state=None):
    runner = SegmentRunner(plan)
    state, metrics = runner.initial_state() if state is None else state, []
    for i in range(segments):
        state, m = runner.segment(state, i)
        metrics.append(runner.rows_of(m))
    return state, metrics


def _assert_same(run_xla, run_kernel):
    (s_x, m_x), (s_k, m_k) = run_xla, run_kernel
    for a, b in zip(jax.tree.leaves(s_x), jax.tree.leaves(s_k), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, atol=1e-5, rtol=1e-5)
        else:
            np.testing.assert_array_equal(b, a)
    for mx, mk in zip(m_x, m_k, strict=True):
        assert mx.keys() == mk.keys()
        for name in mx:
            np.testing.assert_allclose(mk[name], mx[name], atol=1e-5, rtol=1e-5, err_msg=name)
    return m_x


@pytest.mark.parametrize(("kinematics", "randoms"), [("mjx", "xla"), ("closed_form", "kernel")])
def test_the_kernel_equals_the_xla_engine(kinematics, randoms):
    """Two segments of 4 trials of DS and CS (2 replications each, trials of at most 120 steps; replications that
    finish first idle in the loop's last steps; the kernel's loop unrolled to 2 steps an iteration): the kernel's
    runs are the XLA loop's (one step an iteration), with touches and
    time-outs both among the trials, with MJX's kinematics and XLA's random numbers between the kernel's steps,
    and with the closed form and the random numbers inside the kernel (a step is the kernel alone). (The tests
    after a segment run the same code on either path: left out.)"""
    xla = _plans(ch5.build_plan, _ch5_config(kinematics=kinematics))[0]
    # the kernel's loop with 2 steps an iteration (its arithmetic a step is the same; a replication that has done
    # its trials idles in the extra one)
    kernel = _plans(ch5.build_plan, _ch5_config(steps_per_iteration=2, kinematics=kinematics), randoms)[1]
    assert kernel.engine == {"step_kernel": "pallas", "randoms": randoms} and xla.engine == {}
    m = _assert_same(_run(xla, 2), _run(kernel, 2))
    success = np.concatenate([mm["trial_success"].ravel() for mm in m])
    assert 0 < success.sum() < success.size  # trials that reached their goal and trials that timed out


def _ch6_config(steps_per_iteration=1):
    return ch6.Ch6Config(systems=("GRAIL", "DS", "CS", "GRAIL4G"), replications=1,
                         protocol=ch5.Ch5Protocol(trials=16, trials_per_segment=8, test_trials_per_goal=0, max_steps=100),
                         engine=ch5.Ch5Engine(steps_per_iteration=steps_per_iteration))


def _with_goals_formed(plan):
    """The plan's first state with GRAIL's goal units formed on every sphere's event map and one of GRAIL4G's on
    sphere 1's (v = 0.26 there, above the formation threshold 0.25): their trials learn, and the goals match an
    event on those maps (ER-M 0.26 + 0.7 > 0.95)."""
    state = SegmentRunner(plan).initial_state()
    maps = np.asarray(ch6.build_system(_ch6_config()).goals.maps)
    v = np.array(state["all"].memory.goals.v)
    v[0] = np.where(maps.any(axis=0), 0.26, 0.0)  # rows: GRAIL, DS, CS, GRAIL4G
    v[3, 0] = np.where(maps[1], 0.26, 0.0)
    goals = state["all"].memory.goals._replace(v=jax.numpy.asarray(v))
    return {"all": state["all"]._replace(memory=state["all"].memory._replace(goals=goals))}


def test_the_kernel_equals_the_xla_engine_on_chapter_6():
    """Chapter 6's systems (EventGoals: GRAIL, DS, CS and GRAIL4G in one group, one replication each, two segments of
    8 trials of at most 100 steps), some of GRAIL's goals formed at the start: the kernel's runs are the XLA loop's,
    level 1 included (its weights, each trial's lit sphere, IR-V winner and ER-M peak, the goals formed), with
    events, matched goals, given goals reached and time-outs among the trials; the random numbers (the lighting
    draws among them) drawn in the kernel."""
    xla = _plans(ch6.build_plan, _ch6_config())[0]
    kernel = _plans(ch6.build_plan, _ch6_config(steps_per_iteration=2), "kernel")[1]
    assert kernel.engine == {"step_kernel": "pallas", "randoms": "kernel"} and xla.engine == {}
    m = _assert_same(_run(xla, 2, _with_goals_formed(xla)), _run(kernel, 2, _with_goals_formed(kernel)))
    lit = np.concatenate([mm["trial_lit"] for mm in m], axis=1)  # [replications, trials]
    success = np.concatenate([mm["trial_success"] for mm in m], axis=1)
    winner = np.concatenate([mm["trial_winner"] for mm in m], axis=1)
    assert lit[0].sum() >= 2 and (winner[lit > 0] >= 0).all() and (winner[lit == 0] == -1).all()
    assert success[0].sum() >= 1 and success[1:3].sum() >= 1  # a GRAIL goal matched; a given goal reached
    assert 0 < success.sum() < success.size


def test_the_kernel_follows_the_sphere_schedules():
    """Exps. 2 and 3's sphere schedules in the kernel: GRAIL and GRAIL_PE (two replications each, the odd ones with
    spheres 0 and 1's schedules swapped) where sphere 1 lights with probability 0.5, sphere 2 only on its first touch
    and sphere 3 appears at trial 8 (the second segment): the kernel's runs are the XLA loop's, the spheres' state
    (present, times lit) and the schedule's clock included."""
    def config():
        return ch6.Ch6Config(systems=("GRAIL", "GRAIL_PE"), replications=2,
                             protocol=ch5.Ch5Protocol(trials=16, trials_per_segment=8, test_trials_per_goal=0,
                                                      max_steps=100),
                             world=ch6.Ch6World(appears_at=(0, 0, 0, 8), light_probability=(1.0, 0.5, 1.0, 1.0),
                                                light_limit=(0, 0, 1, 0), counterbalance=(0, 1)))
    xla, kernel = _plans(ch6.build_plan, config(), "kernel")
    run_x = _run(xla, 2, _with_goals_formed(xla))
    m = _assert_same(run_x, _run(kernel, 2, _with_goals_formed(kernel)))
    memory = run_x[0]["all"].memory
    assert np.asarray(memory.spheres.present).all() and (np.asarray(memory.trials) == 16).all()
    assert (np.asarray(memory.spheres.lit_count)[:, 2] <= 1).all()
    sphere = np.concatenate([mm["trial_sphere"] for mm in m], axis=1)
    assert (sphere[:, :8] != 3).all() and (np.concatenate([mm["trial_lit"] for mm in m], axis=1).sum() >= 2)


def test_the_kernels_random_numbers_are_the_reference_stream():
    """draw_randoms (the kernel's random numbers, kernels/threefry in lane form) equals step_randoms (jax.random, as
    train_step draws them) bit for bit, for 30 keys: the normal of the action, the next trial's two uniforms, the 4
    start candidates and chapter 6's lighting uniforms."""
    system = ch6.build_system(_ch6_config())
    world, sh = system.world, ch5_step.shapes_of(system)
    keys = jax.vmap(jax.random.key_data)(jax.random.split(jax.random.key(3), 30))
    expected = jax.vmap(lambda k: ch5_step.step_randoms(system, k))(keys)
    got = jax.vmap(lambda k: icub_lanes.draw_randoms(k[0], k[1], world.lo, world.hi, system.spec.start_candidates,
                                                   sh.sphere_lanes))(keys)
    normal, uniforms, candidates, light = got
    np.testing.assert_array_equal(normal, expected[2])
    np.testing.assert_array_equal(uniforms, expected[1])
    np.testing.assert_array_equal(candidates, expected[3])
    np.testing.assert_array_equal(light[:, :sh.spheres], expected[4][:, :sh.spheres])


def test_per_replication_spheres_reach_the_kernels_touches():
    """The kernel's touches read each replication's own spheres (GoalExpertParams.spheres, the calibration's
    candidates): a sphere moved onto one replication's right fingertip is touched there (row 0, lane 0) and
    nowhere else."""
    system = ch5.build_systems(_ch5_config())["CS"]
    world, sh = system.world, ch5_step.shapes_of(system)
    lo, hi = np.asarray(world.lo), np.asarray(world.hi)
    q = np.stack([lo + 0.3 * (hi - lo), lo + 0.6 * (hi - lo)]).astype(np.float32)  # [2 replications, 8]
    cands = np.tile(q[:, None], (1, system.spec.start_candidates, 1))
    spheres = np.tile(np.asarray(world.spheres)[None], (2, 1, 1)) + 1.0  # far from both arms
    spheres[1, 0] = np.asarray(world.fingertips(q[1]))[0]
    rows = np.asarray(ch5_step.touch_rows(world, q, cands, spheres, sh))
    assert rows.shape == (2, sh.rows, sh.lanes)
    expected = np.zeros_like(rows)
    expected[1, :1 + system.spec.start_candidates, 0] = 1  # the configuration and its 4 copies as candidates
    np.testing.assert_array_equal(rows, expected)


def test_the_closed_form_touches_in_the_kernel_equal_the_worlds():
    """closed_form_touch_rows (the kernel's touches with world.kinematics = "closed_form", the closed form in lane
    form) against touch_rows over the world's own closed form (robots/icub_fk, held to MJX and MuJoCo within
    1e-6 m by tests/test_icub_fk.py): 200 random configurations and their 4 candidates each, a sphere placed near
    each configuration's right or left fingertip (0.1 mm inside the radius for the left)."""
    system = ch5.build_systems(_ch5_config(kinematics="closed_form"))["DS"]
    world, sh = system.world, ch5_step.shapes_of(system)
    lo, hi = np.asarray(world.lo), np.asarray(world.hi)
    q = (lo + np.random.default_rng(0).uniform(size=(200, 5, 8)) * (hi - lo)).astype(np.float32)
    tips = np.asarray(jax.vmap(world.fingertips)(q[:, 0]))
    spheres = np.tile(np.asarray(world.spheres)[None], (200, 1, 1))
    spheres[::2, 1] = tips[::2, 0] + [0.03, 0.0, 0.0]  # inside: 3 cm off the right fingertip
    spheres[1::2, 2] = tips[1::2, 1] - [0.0, 0.0, 0.0399]  # inside by 0.1 mm, below the left one
    expected = np.asarray(ch5_step.touch_rows(world, q[:, 0], q[:, 1:], spheres, sh))
    lanes = ch5_step.sphere_lanes(world, jax.numpy.asarray(spheres), 200, sh)
    configs = np.zeros((200, sh.rows, 8), np.float32)
    configs[:, :5] = q
    got = jax.vmap(lambda c, sl: icub_lanes.closed_form_touch_rows(world.closed_form.chains, c, sl,
                                                                  world.params.sphere_radius, sh.spheres))(configs, lanes)
    assert expected[:, 0].sum() >= 200 and expected[:, 1:].sum() > 0
    np.testing.assert_array_equal(np.asarray(got), expected)


@pytest.mark.parametrize("case", ["mjx", "closed_form", "calibration", "ch6"])
def test_the_kernels_lower_for_the_gpu(case):
    """Both kernels (the first action alone, and a step's learning with the next action) lower with Pallas' Triton
    backend: a DS and a CS group with MJX's touches as an input and with the closed form inside, the
    calibration's one-goal, one-expert groups (arrays of one row) and chapter 6's group (level 1's passes in a
    branch)."""
    if case == "ch6":
        cfg = _ch6_config()
        with module_flags((ch5_step, "STEP_KERNEL", "pallas")):
            plan = ch6.build_plan(cfg)
        systems = {"all": ch6.build_system(cfg)}
    elif case == "calibration":
        cfg = _calibration_config()
        with module_flags((ch5_step, "STEP_KERNEL", "pallas")):
            plan = ch5_calibration.build_plan(cfg)
        assert plan.engine["step_kernel"] == "pallas"  # the calibration trains through the kernel when asked
        systems = ch5_calibration.systems_of(cfg, ch5.world_of(cfg))
    else:
        cfg = _ch5_config(kinematics=case)
        systems, plan = ch5.build_systems(cfg), ch5.build_plan(cfg)
    state = SegmentRunner(plan).initial_state()
    text = _gpu_module_text(lambda st, p: ch5_step.train_groups(systems, st, p, interpret=False),
                            {g: state[g] for g in systems}, {g: plan.inputs[g] for g in systems})
    assert text.lower().count("triton") >= 2


def test_what_the_kernel_cannot_run_is_refused(monkeypatch):
    """Goals of another kind and the dynamic world are named as the reason, as is a bad value of
    IMJAX_CH5_STEP_KERNEL; 'auto' on the CPU is the XLA loop."""
    chapter_6 = ch6.build_system(ch6.Ch6Config(systems=("DS",), replications=1))
    assert ch5_step.unsupported(chapter_6) is None
    # 'auto' on a GPU: the kernel for chapter 5's goals and chapter 6's, both checked on a GPU (AUTO_GOALS)
    assert ch5_step.auto_takes(ch5.build_systems(_ch5_config())["DS"]) and ch5_step.auto_takes(chapter_6)
    touch_system = ch5.build_systems(_ch5_config())["DS"]
    other_goals = ge.GoalExpertSystem(touch_system.spec, touch_system.world, 4, goals=_OtherGoals())
    assert "TouchGoals" in ch5_step.unsupported(other_goals)
    dynamic = ch5.build_systems(_ch5_config(backend="dynamic"))["DS"]
    assert "kinematic world" in ch5_step.unsupported(dynamic)
    monkeypatch.setenv(ch5_step.STEP_KERNEL_ENV, "pallas")
    with pytest.raises(ConfigError, match="kinematic world"):
        ch5.build_plan(_ch5_config(backend="dynamic"))
    monkeypatch.setenv(ch5_step.STEP_KERNEL_ENV, "fast")
    with pytest.raises(ValueError, match="IMJAX_CH5_STEP_KERNEL = 'fast'"):
        ch5.build_plan(_ch5_config())
    monkeypatch.setenv(ch5_step.STEP_KERNEL_ENV, "auto")
    assert ch5.build_plan(_ch5_config()).engine == {}  # the CPU: the XLA loop

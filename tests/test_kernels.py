"""Building blocks of the fused kernels against the plain-JAX reference; lowering for the GPU is
checked on the CPU too (Pallas' Triton backend lowers without a GPU)."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.kernels import threefry

# Newer jax (0.11+) lowers Triton kernels without a GPU only for a named abstract GPU; 0.10 lowers them as is
# (and would route an abstract GPU mesh to Mosaic GPU instead).
_H100_MESH = jax.sharding.AbstractMesh(
    (1,), ("gpu",), axis_types=(jax.sharding.AxisType.Auto,),
    abstract_device=jax.sharding.AbstractDevice("NVIDIA H100 80GB HBM3", 132, "gpu"))


def _gpu_module_text(fn, *args):
    """The lowered module text of jit(fn)(*args) for an NVIDIA GPU, made on this CPU."""
    try:
        return jax.jit(fn).trace(*args).lower(lowering_platforms=("cuda",)).as_text()
    except RuntimeError as err:
        if "AbstractDevice" not in str(err):
            raise
    with jax.sharding.use_abstract_mesh(_H100_MESH):
        return jax.jit(fn).trace(*args).lower(lowering_platforms=("cuda",)).as_text()


def _keys(n):
    return [jax.random.key(s) for s in range(n)] + [jax.random.split(jax.random.key(7), n)[i] for i in range(n)]


def test_threefry_equals_jax_random_bit_for_bit():
    for key in _keys(6):
        raw = jax.random.key_data(key)
        np.testing.assert_array_equal(threefry.split(raw, 3), jax.random.key_data(jax.random.split(key, 3)))
        (a1, a2), (b1, b2) = threefry.split2(raw[0], raw[1])
        np.testing.assert_array_equal(jnp.array([[a1, a2], [b1, b2]]), jax.random.key_data(jax.random.split(key)))
        np.testing.assert_array_equal(threefry.random_bits(raw[0], raw[1], 35), jax.random.bits(key, (35,)))
        np.testing.assert_array_equal(threefry.uniform(raw[0], raw[1], 35), jax.random.uniform(key, (35,)))
        np.testing.assert_array_equal(threefry.uniform(raw[0], raw[1], 64)[:35], jax.random.uniform(key, (35,)))


def _chain_kernel(key_ref, out_ref):
    """8 times: (key, sub) = split(key); a row of uniform(sub, 64)."""
    def body(i, key):
        (k1, k2), (s1, s2) = threefry.split2(*key)
        out_ref[pl.ds(i, 1), :] = threefry.uniform(s1, s2, 64)[None, :]
        return k1, k2
    jax.lax.fori_loop(0, 8, body, (key_ref[0], key_ref[1]))


def _chain(raw, interpret):
    return pl.pallas_call(_chain_kernel, out_shape=jax.ShapeDtypeStruct((8, 64), jnp.float32), interpret=interpret,
                          compiler_params=pltriton.CompilerParams(num_warps=4))(raw)


def test_threefry_inside_a_pallas_kernel():
    """Chained split + uniform in a kernel's loop (interpret mode) = the same chain with jax.random."""
    got = _chain(jax.random.key_data(jax.random.key(11)), interpret=True)
    key = jax.random.key(11)
    for i in range(8):
        key, sub = jax.random.split(key)
        np.testing.assert_array_equal(got[i, :35], jax.random.uniform(sub, (35,)))


def test_threefry_kernel_lowers_for_the_gpu():
    raw = jax.random.key_data(jax.random.key(11))
    text = _gpu_module_text(lambda r: _chain(r, interpret=False), raw)
    assert "triton" in text.lower()


def test_grid_features_equal_the_reference_activations():
    from imjax.core import rbf
    from imjax.kernels import lanes
    from imjax.systems.coupled_arm import ArmTaskSpec

    spec = ArmTaskSpec()
    rng = np.random.default_rng(0)
    cases = ((spec.state_grid, (0, 0), (180, 180)), (spec.state_action_grid, (0, 0, -25, -25), (180, 180, 25, 25)))
    for grid, lo, hi in cases:
        for _ in range(20):
            x = rng.uniform(np.array(lo) - 5, np.array(hi) + 5).astype(np.float32)
            ref = rbf.activations(grid, jnp.asarray(x))
            got = lanes.grid_features(grid, [jnp.float32(v) for v in x])
            assert got.shape == (lanes.padded(grid.n_units),)
            np.testing.assert_allclose(got[:grid.n_units], ref, rtol=1e-6, atol=1e-7)
            assert float(jnp.abs(got[grid.n_units:]).sum()) == 0.0


def test_grid_features_lower_for_the_gpu():
    from imjax.kernels import lanes
    from imjax.systems.coupled_arm import ArmTaskSpec

    grid = ArmTaskSpec().state_action_grid

    def kernel(x_ref, w_ref, o_ref):
        feat = lanes.grid_features(grid, [x_ref[0], x_ref[1], x_ref[2], x_ref[3]])
        o_ref[...] = jnp.zeros((8,), jnp.float32) + lanes.lane_dot(w_ref[...], feat)

    def f(x, w):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(x, w)

    x, w = jnp.ones((4,), jnp.float32), jnp.ones((4096,), jnp.float32)
    assert "triton" in _gpu_module_text(f, x, w).lower()


def test_uniform_at_chosen_counters():
    key = jax.random.key(5)
    raw = jax.random.key_data(key)
    counters = 3 + 2 * jax.lax.iota(jnp.uint32, 16)
    np.testing.assert_array_equal(threefry.uniform_at(raw[0], raw[1], counters),
                                  jax.random.uniform(key, (35,))[3::2])


def test_arm_starts_and_touches_equal_the_reference():
    from imjax.envs import arm2d
    from imjax.kernels import lanes

    rng = np.random.default_rng(1)
    for _ in range(200):
        u = jnp.asarray(rng.uniform(size=(16, 2)), jnp.float32)
        centre = jnp.asarray(rng.uniform(-8, 8, size=2), jnp.float32)
        radius = jnp.float32(rng.choice([1.0, 6.0]))  # 6: most candidates touch, some draws all do
        ref = arm2d.start_from_uniform(u, centre, radius)
        got = lanes.start_from_uniform(u[:, 0], u[:, 1], centre[0], centre[1], radius)
        np.testing.assert_array_equal(jnp.stack(got), ref)
        q = jnp.asarray(rng.uniform(0, 180, size=2), jnp.float32)
        assert bool(lanes.hand_touches(q[0], q[1], centre[0], centre[1], radius)) == bool(
            arm2d.touches(q, centre, radius))


def test_arm_parts_lower_for_the_gpu():
    from imjax.kernels import lanes

    def kernel(key_ref, c_ref, o_ref):
        k1, k2 = key_ref[0], key_ref[1]
        counters = 3 + 2 * jax.lax.iota(jnp.uint32, 16)
        ua = threefry.uniform_at(k1, k2, counters)
        ub = threefry.uniform_at(k1, k2, counters + 1)
        a, b = lanes.start_from_uniform(ua, ub, c_ref[0], c_ref[1], 1.0)
        o_ref[...] = jnp.zeros((8,), jnp.float32) + a + b

    def f(key, c):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(key, c)

    raw, c = jax.random.key_data(jax.random.key(0)), jnp.ones((2,), jnp.float32)
    assert "triton" in _gpu_module_text(f, raw, c).lower()


def test_padded_history_and_pei_equal_the_reference():
    from imjax.core import signals
    from imjax.kernels import lanes

    rng = np.random.default_rng(2)
    ref = signals.history_init(8, 40)
    errors, count = jnp.zeros((8, 128), jnp.float32), jnp.zeros((8,), jnp.int32)
    push_ref, push = jax.jit(signals.history_push), jax.jit(lanes.history_push, static_argnums=5)
    pei_ref, pei = jax.jit(signals.pei), jax.jit(lanes.pei, static_argnums=4)
    for step in range(1500):
        k, e, gate = jnp.int32(rng.integers(8)), jnp.float32(rng.uniform()), jnp.bool_(rng.uniform() < 0.9)
        ref = push_ref(ref, k, e, gate)
        errors, count = push(errors, count, k, e, gate, 80)
        if step % 50 == 0:
            for task in range(8):
                for mode in range(3):
                    np.testing.assert_allclose(pei(errors, count, task, mode, 80), pei_ref(ref, task, mode), atol=1e-6)
    np.testing.assert_array_equal(errors[:, :80], ref.errors)
    np.testing.assert_array_equal(count, ref.count)
    assert float(jnp.abs(errors[:, 80:]).sum()) == 0.0 and int(count.min()) >= 80  # PEI was live


def test_padded_history_lowers_for_the_gpu():
    from imjax.kernels import lanes

    def kernel(e_ref, c_ref, o_ref):
        errors, count = lanes.history_push(e_ref[...], c_ref[...], 3, 0.5, True, 80)
        o_ref[...] = jnp.zeros((8,), jnp.float32) + lanes.pei(errors, count, 3, 0, 80)

    def f(e, c):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(e, c)

    e, c = jnp.zeros((8, 128), jnp.float32), jnp.zeros((8,), jnp.int32)
    assert "triton" in _gpu_module_text(f, e, c).lower()


def _expert_step(select, put, output, value, stack, k, feat, feat_next, noise, reached):
    """One expert step of the chapter-4 system: act, TD error, update, put back (§1.2)."""
    from imjax.core import actor_critic

    params = actor_critic.params(0.9, 0.08, 0.8, actor_bias="learned")
    e = select(stack, k)
    o = output(e, feat)
    o_noisy = actor_critic.noisy_command(o, noise)
    delta = actor_critic.td_error(reached.astype(jnp.float32), value(e, feat), value(e, feat_next), reached, 0.9)
    return put(stack, k, actor_critic.update(e, feat, o, o_noisy, delta, params, 1.0)), o, delta


def test_padded_expert_step_equals_the_reference():
    from imjax.core import actor_critic, rbf
    from imjax.kernels import lanes
    from imjax.systems.coupled_arm import ArmTaskSpec

    grid = ArmTaskSpec().state_grid
    rng = np.random.default_rng(3)
    ref = actor_critic.ExpertState(*(jnp.asarray(rng.normal(size=s), jnp.float32) for s in ((8, 2, 100), (8, 2), (8, 100))))
    pad = actor_critic.ExpertState(jnp.pad(ref.actor_w, ((0, 0), (0, 0), (0, 28))), ref.actor_b,
                                   jnp.pad(ref.critic_w, ((0, 0), (0, 28))))
    for i in range(20):
        q, q2 = rng.uniform(0, 180, size=2).astype(np.float32), rng.uniform(0, 180, size=2).astype(np.float32)
        k, noise, reached = i % 8, jnp.asarray(rng.uniform(-0.1, 0.1, 2), jnp.float32), jnp.array(i % 3 == 0)
        ref, o_r, d_r = _expert_step(actor_critic.select, actor_critic.put, actor_critic.actor_output, actor_critic.value,
                                     ref, k, rbf.activations(grid, jnp.asarray(q)), rbf.activations(grid, jnp.asarray(q2)),
                                     noise, reached)
        pad, o_p, d_p = _expert_step(lanes.expert_select, lanes.expert_put, lanes.actor_output, lanes.value, pad, k,
                                     lanes.grid_features(grid, list(q)), lanes.grid_features(grid, list(q2)), noise, reached)
        np.testing.assert_allclose(o_p, o_r, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(d_p, d_r, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(pad.actor_w[..., :100], ref.actor_w, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(pad.critic_w[..., :100], ref.critic_w, rtol=1e-4, atol=1e-5)
    assert float(jnp.abs(pad.critic_w[..., 100:]).sum()) == 0.0  # padding stays 0


def test_padded_expert_step_lowers_for_the_gpu():
    from imjax.core import actor_critic
    from imjax.kernels import lanes
    from imjax.systems.coupled_arm import ArmTaskSpec

    grid = ArmTaskSpec().state_grid

    def kernel(aw_ref, ab_ref, cw_ref, q_ref, o_ref):
        stack = actor_critic.ExpertState(aw_ref[...], ab_ref[...], cw_ref[...])
        feat = lanes.grid_features(grid, [q_ref[0], q_ref[1]])
        new, o, delta = _expert_step(lanes.expert_select, lanes.expert_put, lanes.actor_output, lanes.value, stack, 3,
                                     feat, feat, jnp.zeros((2,), jnp.float32), q_ref[0] > 90.0)
        o_ref[...] = jnp.zeros((8,), jnp.float32) + delta + jnp.sum(new.critic_w)

    def f(*xs):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(*xs)

    args = (jnp.zeros((8, 2, 128)), jnp.zeros((8, 2)), jnp.zeros((8, 128)), jnp.ones((2,)))
    assert "triton" in _gpu_module_text(f, *args).lower()


def _kernel_plans(trials_per_segment, segments, test_trials=2, conditions=None, grouping="width"):
    """One replication of each of the 14 conditions (learning rate 0.1) as an XLA and a Pallas plan."""
    from imjax.experiments import ch4

    conditions = ch4.CONDITION_NAMES if conditions is None else conditions

    def cfg(kernel):
        return ch4.Ch4Config(protocol=ch4.ProtocolConfig(trials=trials_per_segment * segments,
                                                         trials_per_segment=trials_per_segment,
                                                         test_trials_per_task=test_trials),
                             engine=ch4.EngineConfig(grouping=grouping, step_kernel=kernel))

    table = ch4.replication_table(cfg("xla"))
    rows = [next(r for r in table if r.condition == c and r.lr_index in (-1, 6)) for c in conditions]
    return ch4.build_plan(cfg("xla"), rows), ch4.build_plan(cfg("pallas"), rows)


def _run_both(plans, segments):
    from imjax.engine.runner import SegmentRunner

    runs = []
    for plan in plans:
        runner = SegmentRunner(plan)
        state = runner.initial_state()
        metrics = []
        for i in range(segments):
            state, m = runner.segment(state, i)
            metrics.append(runner.rows_of(m))
        runs.append((state, metrics))
    return runs


def _assert_same_runs(runs):
    (s_x, m_x), (s_p, m_p) = runs
    for a, b in zip(jax.tree.leaves(s_x), jax.tree.leaves(s_p)):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, atol=1e-4, rtol=1e-4)
        else:
            np.testing.assert_array_equal(b, a)
    for mx, mp in zip(m_x, m_p):
        for name in mx:
            np.testing.assert_allclose(mp[name], mx[name], atol=1e-4, rtol=1e-4, err_msg=name)
    return m_x


def test_segment_kernel_equals_the_xla_engine():
    """Two segments of 8 trials from a fresh start, every condition: the Pallas kernel (interpret mode)
    and the XLA loop give the same trajectories (integers equal, floats to 1e-4) and test results."""
    m_x = _assert_same_runs(_run_both(_kernel_plans(8, 2), 2))
    assert m_x[1]["train_selections"].sum() == 14 * 8  # every replication did its 8 trials


def test_segment_kernel_variants_equal_the_xla_engine(monkeypatch):
    """The kernel's other layout: wide rows 4,096 lanes at once, the 8 experts and the PEI history in registers
    (the defaults: 256-lane chunks, experts and history in global memory), all conditions in one group (TP and
    SP rows in the wide tiles' column 0) — the same trajectories."""
    from imjax.kernels import ch4_segment

    monkeypatch.setitem(ch4_segment.LAYOUT, "wide", ch4_segment.KernelLayout.parse("8,4096,0"))
    m_x = _assert_same_runs(_run_both(_kernel_plans(5, 1, 0, grouping="single"), 1))
    assert m_x[0]["train_selections"].sum() == 14 * 5


def _assert_width_plan_lowers():
    """Both groups of a width plan (all five predictor families) lower with Pallas' Triton backend."""
    from imjax.experiments import ch4
    from imjax.kernels import ch4_segment
    from imjax.systems.coupled_arm import ArmTaskSpec

    plan = _kernel_plans(500, 1)[1]
    state = plan.init_fn(*plan.init_args)
    conditions = [r["condition"] for r in plan.table]
    for g, system in ch4.group_systems(ArmTaskSpec(), ch4.Ch4Config(), conditions, plan.groups).items():
        def fn(s, inp, system=system):
            return ch4_segment.train_segment(system, s, inp, 500, interpret=False)

        assert "triton" in _gpu_module_text(fn, state[g], plan.inputs[g]).lower()


def test_segment_kernel_lowers_for_the_gpu(monkeypatch):
    """Both width groups' kernels (all five predictor families) lower with Pallas' Triton backend, with both
    sides of each layout option: the narrow group with 4,096-lane rows and the experts and PEI history in
    registers, the wide one with 256-lane chunks and both in memory (the code of each option is the same in
    both groups)."""
    from imjax.kernels import ch4_segment

    monkeypatch.setitem(ch4_segment.LAYOUT, "narrow", ch4_segment.KernelLayout(4, 4096, False, history_in_memory=False))
    monkeypatch.setitem(ch4_segment.LAYOUT, "wide", ch4_segment.KernelLayout(8, 256, True, history_in_memory=True))
    _assert_width_plan_lowers()


def test_segment_kernel_rejects_what_it_cannot_run():
    import pytest

    from imjax.kernels import ch4_segment
    from imjax.systems.coupled_arm import ArmTaskSpec, CoupledArmSystem

    with pytest.raises(ValueError, match="max_steps = 40"):
        ch4_segment.check_supported(CoupledArmSystem(ArmTaskSpec(max_steps=40), ("tp",)))
    with pytest.raises(ValueError, match="pei_window = 80"):
        ch4_segment.check_supported(CoupledArmSystem(ArmTaskSpec(pei_window=80), ("tp",)))
    from imjax.core import rbf

    wider = ArmTaskSpec(state_action_grid=rbf.RBFGrid((0, 0, -25, -25), (180, 180, 25, 25), (10, 10, 7, 7)))
    with pytest.raises(ValueError, match="100 × 49 units"):
        ch4_segment.check_supported(CoupledArmSystem(wider, ("sap",)))
    ch4_segment.check_supported(CoupledArmSystem(wider, ("tp",)))  # the grid is used only by SAP and KB


def test_auto_engine_settings_by_backend():
    """auto = the Pallas kernel with width groups on a GPU (XLA if the kernel cannot run the shapes), the XLA
    loop with one group per family on a CPU; explicit settings are kept."""
    from imjax.kernels.dispatch import resolve_engine
    from imjax.systems.coupled_arm import ArmTaskSpec

    spec = ArmTaskSpec()
    assert resolve_engine("auto", "auto", spec, "gpu") == ("pallas", "width")
    assert resolve_engine("auto", "auto", spec, "cpu") == ("xla", "family")
    assert resolve_engine("auto", "auto", ArmTaskSpec(max_steps=40), "gpu") == ("xla", "single")
    assert resolve_engine("xla", "single", spec, "gpu") == ("xla", "single")
    assert resolve_engine("pallas", "auto", spec, "cpu") == ("pallas", "family")


def test_segment_kernel_with_several_replications_per_program(monkeypatch):
    """4 replications per program (the per-replication step vmapped inside the kernel, in lock-step, a finished
    replication left as it was; 14 rows padded to 16; all kinds in the wide tiles): the same trajectories as
    the XLA engine in interpret mode; off interpret mode it is refused by name (the GPU's Triton rejects it)."""
    import pytest

    from imjax.kernels import ch4_segment

    for group, warps in (("narrow", 4), ("wide", 8)):
        monkeypatch.setitem(ch4_segment.LAYOUT, group, ch4_segment.KernelLayout(warps, reps_per_program=4))
    m_x = _assert_same_runs(_run_both(_kernel_plans(5, 1, 0, grouping="single"), 1))
    assert m_x[0]["train_selections"].sum() == 14 * 5
    with pytest.raises(ValueError, match="reps_per_program = 4 runs in interpret mode only"):
        _assert_width_plan_lowers()


def test_kernel_layout_text_and_refusals():
    """Kernel layouts from text (the form of IMJAX_CH4_KERNEL_LAYOUT): defaults filled, round trip, and bad
    values refused naming the problem — at import too, naming the variable, before any compute."""
    import os
    import re
    import subprocess
    import sys

    import pytest

    from imjax.kernels.ch4_segment import KernelLayout, parse_layouts

    assert KernelLayout.parse("2") == KernelLayout(2, 4096, False, 1)
    assert parse_layouts("narrow=1,4096,1 ; wide=2,512,1,1,1") == {
        "narrow": KernelLayout(1, 4096, True), "wide": KernelLayout(2, 512, True, 1, history_in_memory=True)}
    for layout in (KernelLayout(2, 512, True, 4), KernelLayout(1, 256, True, 1, True)):
        assert KernelLayout.parse(layout.text()) == layout
    for text, message in (("narrow=3", "num_warps = 3 must be a power of two"), ("middle=4", "must be one of"),
                          ("wide=4,512,2", "MEMORY 0|1"), ("wide=4,512,1,3", "reps_per_program = 3"),
                          ("wide=4,512,1,1,2", "HISTORY 0|1"), ("wide=1,2,3,4,5,6", "expected WARPS")):
        with pytest.raises(ValueError, match=re.escape(message)):
            parse_layouts(text)
    env = {**os.environ, "IMJAX_CH4_KERNEL_LAYOUT": "wide=six"}
    r = subprocess.run([sys.executable, "-c", "import imjax.kernels.ch4_segment"], env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "IMJAX_CH4_KERNEL_LAYOUT: kernel layout 'six'" in r.stderr

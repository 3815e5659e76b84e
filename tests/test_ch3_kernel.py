"""The chapter-3 Pallas segment kernel (imjax/kernels/ch3_segment.py) against the XLA step it fuses
(systems/dopamine.py): the same trajectories (integers equal, floats to rounding) in interpret mode on the
CPU, from states that take every branch of the step; and both set-ups' kernels lower for the GPU."""

import jax
import jax.numpy as jnp
import numpy as np

from imjax.envs import arm2d
from imjax.experiments import ch3
from imjax.kernels import ch3_segment
from imjax.systems import dopamine as d

from .test_kernels import _gpu_module_text

CFG = ch3.Ch3Config()
# per replication: condition, the §2.5 variant, and how its first trial starts
ROWS = (("intrinsic", "default", "holding at the mouth"),
        ("intrinsic", "touch_flag=rbf+off_retina=clip+grasp_error=noise+carry=snap", "holding at the mouth"),
        ("extrinsic", "default", "letting go off the table"),
        ("subtasks", "default", "a normal start"),
        ("intrinsic", "grasp_error=change+actor_bias=learned+predictor_bias=learned+predictor_displacement=before_noise",
         "a normal start"))


def _joints_for(x, y):
    """(α, β) in degrees whose hand is at (x, y): the two-link arm's inverse kinematics (elbow β ≥ 0)."""
    length = arm2d.SEGMENT_LENGTH
    beta = np.arccos((x * x + y * y - 2 * length ** 2) / (2 * length ** 2))
    alpha = np.arctan2(y, x) % (2 * np.pi) - np.arctan2(length * np.sin(beta), length + length * np.cos(beta))
    return np.degrees([alpha, beta]).astype(np.float32)


def _crafted(state):
    """A group's state whose first trials hold food at the mouth (grasp always on: it may be eaten), let it go
    off the table (grasp always off: it falls) or start normally, by ROWS; later trials start normally."""
    q = _joints_for(-3.5, -1.2)  # the hand just above the mouth's centre
    hand = np.asarray(arm2d.hand_position(jnp.asarray(q)))
    assert np.allclose(hand, [-3.5, -1.2], atol=1e-4) and ((q >= 0) & (q <= 180)).all()
    world, arm = state.world, state.arm
    for r, (_, _, start) in enumerate(ROWS):
        if start == "a normal start":
            continue
        world = world._replace(q=world.q.at[r].set(q), food=world.food.at[r].set(hand), held=world.held.at[r].set(True))
        arm = arm._replace(actor_b=arm.actor_b.at[r, 2].set(5.0 if start == "holding at the mouth" else -5.0))
    return state._replace(world=world, arm=arm)


def _at(tree, path):
    """The leaf of tree at a tree_flatten_with_path path (sequence, dict and attribute keys)."""
    for key in path:
        tree = tree[key.idx] if hasattr(key, "idx") else tree[key.key] if hasattr(key, "key") else getattr(tree, key.name)
    return tree


def test_the_kernel_equals_the_xla_loop_in_both_setups(monkeypatch):
    """One 3-trial training segment of both set-ups' groups through the engine (the plan's trainer: both
    groups in one launch): eating, falling, time-outs (the evaluation-only extra step), the distractor
    (set-up 2), the four conditions, the §2.5 codings, row chunks 8 (the default) and 16 (the event grids'
    last chunk half padding). The kernel's states and metrics equal the XLA loop's (integers exactly, floats
    to rounding), and the branches were taken (food eaten, a trial ended at its first step)."""
    from imjax.engine.runner import SegmentRunner

    trials = 3
    rows = [{"setup": s, "condition": c, "reward_eat": 15.0, "variant": v, "rep": 0} for s in ch3.SETUPS for c, v, _ in ROWS]

    def segment(kernel):
        cfg = ch3.Ch3Config(protocol=ch3.Ch3Protocol(trials=trials, trials_per_segment=trials, test_trials=0),
                            engine=ch3.Ch3Engine(step_kernel=kernel))
        runner = SegmentRunner(ch3.build_plan(cfg, rows))
        return runner.segment({g: _crafted(st) for g, st in runner.initial_state().items()}, 0)

    ref, m_ref = segment("xla")
    for layout in (ch3_segment.KernelLayout(), ch3_segment.KernelLayout(1, 16)):
        monkeypatch.setattr(ch3_segment, "LAYOUT", layout)
        got, m_got = segment("pallas")
        for path, a in jax.tree_util.tree_flatten_with_path((ref, m_ref))[0]:
            a, b = np.asarray(a), np.asarray(_at((got, m_got), path))
            name = f"{layout.text()}: {jax.tree_util.keystr(path)}"
            if a.dtype.kind == "f":
                np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6, err_msg=name)
            else:
                np.testing.assert_array_equal(b, a, err_msg=name)
    for g, blk in ((g, st.block) for g, st in ref.items()):
        assert int(blk.eaten[:2].sum()) >= 1, g  # held at the mouth: eaten
        assert int(blk.active_steps[2]) <= 1 + 2 * 40, g  # let go off the table: its first trial fell at once
        assert float(jnp.abs(ref[g].pred_w[:2]).max()) > 0 and float(jnp.abs(ref[g].pred_w[2:4]).max()) == 0.0
        assert float(jnp.abs(ref[g].pred_b[4]).max()) > 0 and float(jnp.abs(ref[g].pred_b[:4]).max()) == 0.0  # learned
        assert float(jnp.abs(ref[g].arm.actor_b[3]).max()) == 0.0  # fixed biases (rows 0-2 are crafted)


def test_groups_whose_specs_differ_beyond_the_distractor_are_refused():
    import pytest

    from imjax.envs import eye_arm

    one = d.DopamineSystem(ch3.spec_of(CFG, 1), 3)
    other = d.DopamineSystem(d.DopamineSpec(world=eye_arm.EyeArmParams(max_steps=20)), 3)
    assert ch3_segment.shared_spec([one, d.DopamineSystem(ch3.spec_of(CFG, 2), 3)]) == one.spec
    with pytest.raises(ValueError, match="differ only in the distractor"):
        ch3_segment.shared_spec([one, other])


def test_the_kernel_lowers_for_the_gpu():
    """Both set-ups' groups in one launch lower with Pallas' Triton backend, in two layouts."""
    systems, states, params = {}, {}, {}
    for setup in ch3.SETUPS:
        g = ch3.group_name(setup)
        systems[g] = d.DopamineSystem(ch3.spec_of(CFG, setup), 500)
        params[g] = jax.tree.map(lambda *x: jnp.stack(x), *[ch3.params_of(CFG, "intrinsic", 15.0)] * 2)
        states[g] = jax.vmap(systems[g].init)(jax.random.split(jax.random.key(0), 2), params[g])
    for layout in (ch3_segment.KernelLayout(), ch3_segment.KernelLayout(4, 16)):
        text = _gpu_module_text(lambda s, p, layout=layout: ch3_segment.train_groups(
            systems, s, p, 500, interpret=False, layout=layout), states, params)
        assert "triton" in text.lower()


def test_kernel_layouts_parse_and_bad_ones_are_refused():
    import pytest

    assert ch3_segment.KernelLayout.parse("4,16") == ch3_segment.KernelLayout(4, 16)
    assert ch3_segment.KernelLayout.parse("2").text() == "2,8"
    for bad, words in (("3", "num_warps = 3"), ("1,12", "row_chunk = 12"), ("1,128", "row_chunk = 128"),
                       ("a,b", "expected WARPS")):
        with pytest.raises(ValueError, match=words):
            ch3_segment.KernelLayout.parse(bad)


def test_auto_is_the_kernel_on_a_gpu_only():
    from imjax.kernels import dispatch

    assert dispatch.resolve_step_kernel("auto", "gpu") == "pallas"
    assert dispatch.resolve_step_kernel("auto", "cpu") == "xla"
    assert dispatch.resolve_step_kernel("xla", "gpu") == "xla"
    plan = ch3.build_plan(CFG, ch3.replication_table(CFG)[:2])
    assert plan.engine["step_kernel"] == ("pallas" if jax.default_backend() == "gpu" else "xla")

"""Engine invariants: determinism, batch = singles, resume = uninterrupted, sharding, no recompiles."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.engine import RunDirectoryError, run
from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch4
from imjax.experiments.registry import config_from_dict
from tests.golden_configs import CH4

# every condition once, 3 segments of 8 trials: the golden run's shapes (its program is compiled once for
# both), another seed
SMALL = config_from_dict({**CH4, "seed": 0})
TPS = SMALL.protocol.trials_per_segment


def _same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def reference():
    return run(ch4.build_plan(SMALL), None, progress=False)


def test_shapes_ranges_and_determinism(reference):
    m = reference.metrics
    n = len(ch4.replication_table(SMALL))
    assert m["test_success"].shape == (n, 3, 8)
    assert m["train_selections"].sum(axis=2).tolist() == [[TPS] * 3] * n
    assert np.all((m["test_success"] >= 0) & (m["test_success"] <= 1))
    assert all(np.all(np.isfinite(v)) for v in m.values())
    again = run(ch4.build_plan(SMALL), None, progress=False)
    _same(reference.metrics, again.metrics)


def test_batch_equals_single_runs(reference):
    rows = ch4.replication_table(SMALL)
    for i in (0, 5, len(rows) - 1):
        single = run(ch4.build_plan(SMALL, [rows[i]]), None, progress=False)
        for k, v in reference.metrics.items():
            np.testing.assert_array_equal(single.metrics[k][0], v[i], err_msg=f"{k} row {i}")


def test_resume_equals_uninterrupted(tmp_path, reference, monkeypatch):
    from imjax.engine import runner

    plan = ch4.build_plan(SMALL)
    # the manifest names the commit checked out as the call starts, not one the checkout moved on to later
    monkeypatch.setattr(runner, "git_commit", lambda: "later" if (tmp_path / "r" / "checkpoint.npz").exists() else "start")
    part = run(plan, tmp_path / "r", progress=False, max_segments=2, checkpoint_every=1, config_text="x")
    assert part.segments_done == 2 and not part.manifest["complete"] and part.manifest["git_commit"] == "start"
    ints = [k for k, v in reference.metrics.items() if v.dtype.kind in "iu"]
    with np.load(tmp_path / "r" / "checkpoint.npz") as z:  # its metrics packed, as metrics_compact.npz is
        assert ints and all(f"metric_{k}.dtype" in z.files and z[f"metric_{k}"].itemsize < 4 for k in ints)
    (tmp_path / "r" / "metrics.npz").unlink()  # resuming needs the checkpoint alone (full_runs.sh carries no more)
    with pytest.raises(RunDirectoryError, match="already exists"):
        run(plan, tmp_path / "r", progress=False, config_text="x")
    full = run(ch4.build_plan(SMALL), tmp_path / "r", resume=True, progress=False, config_text="x")
    assert full.manifest["complete"]
    _same(reference.metrics, full.metrics)
    manifest = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert manifest["segments_done"] == 3 and len(manifest["calls"]) == 2
    assert manifest["call_segments"] == [2, 3] and manifest["call_devices"] == ["1 × cpu (cpu)"] * 2
    with pytest.raises(RunDirectoryError, match="another config"):
        run(ch4.build_plan(SMALL), tmp_path / "r", resume=True, progress=False, config_text="y")


def test_a_run_resumed_on_another_device_names_each_with_its_segments(tmp_path, reference):
    """A checkpoint written before calls recorded their devices (no calls_device, calls_segments) takes the
    device of the manifest beside it; the resumed run's manifest and report text name both devices."""
    from imjax.analysis.run_info import device_text

    plan = ch4.build_plan(SMALL)
    run(plan, tmp_path / "r", progress=False, max_segments=2, checkpoint_every=1, config_text="x")
    ckpt, manifest_path = tmp_path / "r" / "checkpoint.npz", tmp_path / "r" / "manifest.json"
    with np.load(ckpt) as z:
        old = {k: z[k] for k in z.files if k not in ("calls_device", "calls_segments")}
    np.savez(ckpt, **old)
    manifest = json.loads(manifest_path.read_text())
    manifest["device"] = {"count": 1, "kinds": ["NVIDIA H200"], "platform": "gpu"}
    manifest_path.write_text(json.dumps(manifest))
    full = run(plan, tmp_path / "r", resume=True, progress=False, config_text="x")
    _same(reference.metrics, full.metrics)
    manifest = json.loads(manifest_path.read_text())
    assert manifest["call_devices"] == ["1 × NVIDIA H200 (gpu)", "1 × cpu (cpu)"]
    assert manifest["call_segments"] == [2, 3]
    assert device_text(manifest) == "1 × NVIDIA H200 (gpu) for segments 1-2, 1 × cpu (cpu) for segments 3-3"


def test_no_recompilation_when_swept_values_change():
    # any config: the invariant is size-free (one group: one program copy to compile)
    narrow = dataclasses.replace(SMALL, conditions=("PEI-TP", "PE-SP"), engine=ch4.EngineConfig(grouping="single"))
    plan = ch4.build_plan(narrow)
    runner = SegmentRunner(plan)
    state = runner.initial_state()
    runner.segment(state, 0)
    compiled = runner.compiled
    other = ch4.build_plan(dataclasses.replace(narrow, predictor=ch4.PredictorConfig(lrs=(0.5,))))
    runner2 = SegmentRunner(other)
    # the same compiled program serves other learning rates: the inputs are data, not constants
    state2, m2, _ = compiled(runner2.initial_state(), runner2.inputs, jnp.int32(0))
    jax.block_until_ready(m2)
    seg = jax.jit(plan.segment_fn)
    s = plan.init_fn(*plan.init_args)
    seg(s, plan.inputs, jnp.int32(0))
    seg(other.init_fn(*other.init_args), other.inputs, jnp.int32(1))
    assert seg._cache_size() == 1


def test_single_group_equals_one_group_per_family(reference):
    plan = ch4.build_plan(dataclasses.replace(SMALL, engine=ch4.EngineConfig(grouping="single")))
    assert set(plan.groups) == {"all"}
    assert set(ch4.build_plan(SMALL).groups) == {"sap", "kb", "tp", "sp", "none"}  # auto on a CPU
    _same(reference.metrics, run(plan, None, progress=False).metrics)
    width = ch4.build_plan(dataclasses.replace(SMALL, engine=ch4.EngineConfig(grouping="width")))
    assert set(width.groups) == {"wide", "narrow"}
    _same(reference.metrics, run(width, None, progress=False).metrics)


def test_steps_per_iteration_changes_only_float_rounding(reference):
    # unrolled steps are fused differently by XLA: same trajectory, last-bit differences in floats; a
    # replication's numbers do not depend on the others (batch = singles) nor on the grouping, so a few
    # conditions in one group (one program copy to compile) suffice
    conditions = ("PEI-SAP-TD", "PE-KB", "PE-SP", "RND")
    cfg = dataclasses.replace(SMALL, conditions=conditions,
                              engine=ch4.EngineConfig(steps_per_iteration=3, grouping="single"))
    m = run(ch4.build_plan(cfg), None, progress=False).metrics
    index = {(r.condition, r.lr_index, r.rep): i for i, r in enumerate(ch4.replication_table(SMALL))}
    rows = [index[r.condition, r.lr_index, r.rep] for r in ch4.replication_table(cfg)]  # the same replications
    for k, v in reference.metrics.items():
        if v.dtype.kind in "iu":
            np.testing.assert_array_equal(m[k], v[rows], err_msg=k)
        else:
            np.testing.assert_allclose(m[k], v[rows], rtol=1e-5, atol=1e-6, err_msg=k)


def test_max_seconds_stops_with_a_checkpoint(tmp_path, reference):
    part = run(ch4.build_plan(SMALL), tmp_path / "r", progress=False, max_seconds=0.0, config_text="x")
    assert part.segments_done == 1 and (tmp_path / "r" / "checkpoint.npz").exists()
    full = run(ch4.build_plan(SMALL), tmp_path / "r", resume=True, progress=False, config_text="x")
    _same(reference.metrics, full.metrics)


def test_max_seconds_counts_from_the_commands_start(tmp_path):
    """--max-seconds counts from the command's start (imjax.cli passes call_start), not from run's: a call
    that began 100 s ago with a 50-second limit does one segment and stops with a checkpoint."""
    import time

    part = run(ch4.build_plan(SMALL), tmp_path / "r", progress=False, max_seconds=50.0, config_text="x",
               call_start=time.perf_counter() - 100.0)
    assert part.segments_done == 1 and not part.manifest["complete"] and part.manifest["wall_seconds_this_call"] > 100


def test_sharded_equals_unsharded_and_the_scaling_bench():
    """On 4 forced CPU devices (one process): every group padded to the device count and sharded equals the
    unsharded run, for the XLA loop (through `imjax bench scaling`, which runs one device then all and
    compares every array) and for the Pallas kernel (interpret mode)."""
    script = textwrap.dedent("""
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        os.environ["JAX_PLATFORMS"] = "cpu"
        import dataclasses, jax, numpy as np
        sys.path.insert(0, os.getcwd())
        from tests.test_engine import SMALL
        from imjax.bench import scaling
        from imjax.engine import run
        from imjax.experiments import ch4
        assert len(jax.devices()) == 4
        # ODD's TP group (4 replications) divides by 4; its group of 5 (RND) gets padded to 8
        ODD = dataclasses.replace(SMALL, conditions=("PEI-TP", "RND"), replications=4, replications_no_predictor=5,
                                 predictor=ch4.PredictorConfig(lrs=(0.05,)))
        cfg = scaling.sweep_slice_config(ODD.protocol.trials_per_segment, "auto", base=ODD)
        assert cfg.protocol.trials == ODD.protocol.trials_per_segment and cfg.conditions == ODD.conditions
        out = scaling.scaling(cfg)
        assert out["runs"]["one_device"]["devices"]["count"] == 1 and out["runs"]["all_devices"]["devices"]["count"] == 4
        assert out["segments"] == 1 and out["speedup"] > 0
        assert out["engine"]["grouping"] == "family" and out["engine"]["step_kernel"] == "xla"  # auto on a CPU
        assert {"test_success", "steps", "train_selections"} <= set(out["max_abs_difference"])  # every metric compared
        print("SCALING-OK", out["identical"], max(out["max_abs_difference"].values()))
        # the Pallas segment kernel (interpret mode) sharded too: one width group of 4 + 5, padded to 12
        KERNEL = dataclasses.replace(ODD, conditions=("PEI-TP", "RND"),
                                     protocol=ch4.ProtocolConfig(trials=10, trials_per_segment=10, test_trials_per_task=2),
                                     engine=ch4.EngineConfig(grouping="width", step_kernel="pallas"))
        a = run(ch4.build_plan(KERNEL), None, progress=False)
        b = run(ch4.build_plan(KERNEL), None, progress=False, devices=jax.devices()[:1])
        for k in a.metrics:
            np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
        assert a.metrics["steps"].shape[0] == len(ch4.replication_table(KERNEL))
        print("SHARDED-OK", a.manifest["device"]["count"])
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert "SHARDED-OK 4" in out.stdout and "SCALING-OK True 0.0" in out.stdout, out.stderr[-3000:]


def test_compact_metrics_unpack_to_the_same_arrays():
    """engine.store.pack is lossless: integers in a smaller type, test success as counts (jnp.mean's float32
    k × (1/n)), other floats as they are; each comes back bit for bit."""
    from imjax.engine import store

    k = np.arange(51)
    means = np.asarray(jax.jit(lambda a: jnp.mean(a, axis=1))((k[:, None] > np.arange(50)[None, :]).astype(np.float32)))
    parts = {**store.pack("test_success", means, trials=50), **store.pack("selections", np.arange(600, dtype=np.int32)),
             **store.pack("signal", np.linspace(-1, 1, 7, dtype=np.float32), trials=50)}
    assert parts["test_success"].dtype == np.uint8 and parts["selections"].dtype == np.uint16
    assert parts["signal"].dtype == np.float32  # not a mean of 50 outcomes: stored as it is
    out = store.unpack(parts)
    np.testing.assert_array_equal(out["test_success"], means)
    assert out["selections"].dtype == np.int32 and out["test_success"].dtype == np.float32
    np.testing.assert_array_equal(out["selections"], np.arange(600))


def _infinite_critic_rate(plan, conditions=None):
    """The plan with an infinite critic learning rate (beyond the config's range) for the replications of
    `conditions` (None: all): their weights and TD signal turn NaN in their first segment."""
    for inputs in (plan.inputs, plan.init_args[0]):
        for g, inp in inputs.items():
            rows = [plan.table[i]["condition"] for i in plan.groups[g]]
            hit = jnp.asarray([conditions is None or c in conditions for c in rows])
            lr = inp.params.expert.lr_critic
            expert = inp.params.expert._replace(lr_critic=jnp.where(hit, jnp.inf, lr))
            inputs[g] = inp._replace(params=inp.params._replace(expert=expert))
    return plan


def test_a_diverging_run_stops_naming_the_replication_and_keeps_its_last_good_checkpoint(tmp_path):
    """An infinite critic learning rate makes the weights and the TD signal NaN at once: the run stops at
    that segment, naming the replication and the checkpoint it keeps; the call writes nothing."""
    from imjax.engine import DivergenceError

    cfg = dataclasses.replace(SMALL, conditions=("TD",))
    run(ch4.build_plan(cfg), tmp_path / "r", progress=False, max_segments=1, checkpoint_every=1, config_text="x")
    with pytest.raises(DivergenceError, match=r"segment 2: non-finite values in .*signal_mean.* of 1 replication\(s\): "
                                              r"\(condition TD, lr_index -1, lr nan; rep 0\); the run stopped, its "
                                              r"checkpoint after segment 1 is kept"):
        run(_infinite_critic_rate(ch4.build_plan(cfg)), tmp_path / "r", resume=True, progress=False,
            checkpoint_every=1, config_text="x")
    with np.load(tmp_path / "r" / "checkpoint.npz") as z:
        assert int(z["segments_done"]) == 1
    with np.load(tmp_path / "r" / "metrics.npz") as z:  # the first call's files, as they were
        assert z["test_success"].shape[1] == 1
    assert json.loads((tmp_path / "r" / "manifest.json").read_text())["segments_done"] == 1


def test_divergence_is_reported_at_its_segment_naming_every_replication_and_no_checkpoint_that_is_not_there(tmp_path):
    """With checkpoint_every = 4, NaN from segment 1 is reported at segment 1 (the state is checked inside
    every segment's program), every diverged replication is named (TD by its metrics, PE-TP by its state:
    its expert's signal is not a metric), and no checkpoint is claimed where none was written."""
    from imjax.engine import DivergenceError

    cfg = dataclasses.replace(SMALL, conditions=("TD", "PE-TP", "RND"), replications=1, replications_no_predictor=2,
                              predictor=ch4.PredictorConfig(lrs=(0.1,)))
    plan = _infinite_critic_rate(ch4.build_plan(cfg), ("TD", "PE-TP"))
    with pytest.raises(DivergenceError) as e:
        run(plan, tmp_path / "r", progress=False, checkpoint_every=4, config_text="x")
    text = str(e.value)
    assert text.startswith("segment 1: non-finite values in ") and "the state" in text
    assert "3 replication(s): (condition TD, lr_index -1, lr nan; rep 0-1); (condition PE-TP, lr_index 0, lr 0.1; rep 0)" \
        in text and "RND" not in text, text
    assert "no checkpoint had been written" in text and not (tmp_path / "r" / "checkpoint.npz").exists()


def test_overwrite_replaces_only_what_imjax_wrote_and_refuses_any_other_folder(tmp_path):
    """--overwrite removes the run it replaces (report, figures, metrics: a report reads metrics_compact.npz
    first) and keeps the user's files beside it; a folder without imjax's signature is refused, whatever it
    holds (a config.toml too); a file or an unwritable folder as the run directory is refused by name."""
    from imjax.engine import store
    from imjax.engine.runner import CHECKPOINT, MARKER, prepare_run_dir

    names = (CHECKPOINT, store.METRICS, store.COMPACT, "manifest.json", "config.toml", "report.md", "scores.csv",
             "figures/ranking.png", ".metrics.npz.x1.imjax-tmp", MARKER, "notes.txt", "src/mine.py")
    for name in names:
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text("old")
    with pytest.raises(RunDirectoryError, match="already exists"):
        prepare_run_dir(tmp_path, resume=False, overwrite=False)
    prepare_run_dir(tmp_path, resume=False, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [MARKER, "notes.txt", "src"]
    assert (tmp_path / MARKER).read_text() != "old"  # the new run's marker
    project = tmp_path / "project"
    for name in ("config.toml", "notes.txt", "src/main.py"):
        (project / name).parent.mkdir(parents=True, exist_ok=True)
        (project / name).write_text("mine")
    with pytest.raises(RunDirectoryError, match="is not a run directory written by imjax"):
        prepare_run_dir(project, resume=False, overwrite=True)
    assert sorted(p.name for p in project.iterdir()) == ["config.toml", "notes.txt", "src"]
    with pytest.raises(RunDirectoryError, match="is a file"):
        prepare_run_dir(project / "notes.txt", resume=False, overwrite=True)
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    if not os.access(locked, os.W_OK):  # (root may write anywhere)
        with pytest.raises(RunDirectoryError, match="cannot write in run directory"):
            prepare_run_dir(locked / "run", resume=False, overwrite=False)


def test_an_overwrite_keeps_the_old_run_until_the_new_one_has_compiled(tmp_path, monkeypatch):
    """A new run whose program fails to compile leaves the run it was to replace as it was."""
    from imjax.engine import runner as runner_module

    cfg = dataclasses.replace(SMALL, conditions=("RND",), replications_no_predictor=2)
    run(ch4.build_plan(cfg), tmp_path / "r", progress=False, config_text="x")
    before = {p.name: p.read_bytes() for p in (tmp_path / "r").iterdir() if p.is_file()}

    def fails(self, state):
        raise RuntimeError("compile failed")

    monkeypatch.setattr(runner_module.SegmentRunner, "compile", fails)
    with pytest.raises(RuntimeError, match="compile failed"):
        run(ch4.build_plan(cfg), tmp_path / "r", overwrite=True, progress=False, config_text="y")
    assert {p.name: p.read_bytes() for p in (tmp_path / "r").iterdir() if p.is_file()} == before


def test_a_refused_resume_changes_nothing_and_a_killed_calls_time_is_kept(tmp_path, monkeypatch, reference):
    """Resume with another config is refused before any file changes; a call killed after its second
    checkpoint (here: an exception in the third segment) leaves its time in the checkpoint, the resumed
    run's manifest counts both calls, and the temporary file of a write killed mid-way is gone."""
    from imjax.engine import runner as runner_module

    plan = ch4.build_plan(SMALL)
    segment = runner_module.SegmentRunner.segment

    def killed_in_third_segment(self, state, index):
        if index == 2:
            raise KeyboardInterrupt
        return segment(self, state, index)

    monkeypatch.setattr(runner_module.SegmentRunner, "segment", killed_in_third_segment)
    with pytest.raises(KeyboardInterrupt):
        run(plan, tmp_path / "r", progress=False, checkpoint_every=1, config_text="x")
    monkeypatch.undo()
    assert not (tmp_path / "r" / "manifest.json").exists()  # the killed call wrote no manifest
    (tmp_path / "r" / ".metrics.npz.abc.imjax-tmp").write_bytes(b"half")
    before = {p.name: p.read_bytes() for p in (tmp_path / "r").iterdir()}
    with pytest.raises(RunDirectoryError, match="another config"):
        run(plan, tmp_path / "r", resume=True, progress=False, config_text="y")
    assert {p.name: p.read_bytes() for p in (tmp_path / "r").iterdir()} == before
    full = run(plan, tmp_path / "r", resume=True, progress=False, config_text="x")
    _same(reference.metrics, full.metrics)
    calls = json.loads((tmp_path / "r" / "manifest.json").read_text())["calls"]
    assert len(calls) == 2 and calls[0] > 0
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [
        ".imjax-run", ".imjax.lock", "checkpoint.npz", "config.toml", "manifest.json", "metrics.npz", "replications.json"]

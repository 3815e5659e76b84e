"""The segment loop: sharded over the devices, checkpointed, resumable, with a manifest.

The replication axis of every group is padded to a multiple of the device count and sharded over
a 1-D mesh ("rep") with ``shard_map``: each device runs its own while_loop on its replications,
with no communication inside a segment. Python acts only at segment boundaries. Under
``jax.distributed`` the mesh spans every process's devices (engine/distributed.py): each process
checkpoints its own share, and process 0 writes the run directory.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from imjax.engine import distributed, io, store
from imjax.engine.plan import Plan
from imjax.engine.progress import Progress
from imjax.engine.segment import pad_rows

CHECKPOINT = "checkpoint.npz"
AXIS = "rep"


class RunDirectoryError(RuntimeError):
    """The run directory exists (and neither resume nor overwrite was asked) or does not match."""


class DivergenceError(RuntimeError):
    """A segment produced a non-finite value: the run stops, keeping its last good checkpoint."""


def _describe_rows(table: list[dict], rows) -> str:
    """The first replications of `rows`, as their table entries (condition, learning rate, rep, ...)."""
    shown = ", ".join("(" + ", ".join(f"{k} {v}" for k, v in table[i].items()) + ")" for i in list(rows)[:5])
    return f"{len(rows)} replication(s): {shown}" + (", …" if len(rows) > 5 else "")


def check_finite_metrics(metrics: dict[str, np.ndarray], table: list[dict], segment: int) -> None:
    """Refuse a segment whose metrics hold NaN or ±inf, naming the metrics and the replications."""
    bad = {name: np.flatnonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1))
           for name, a in metrics.items() if a.dtype.kind == "f"}
    bad = {name: rows for name, rows in bad.items() if len(rows)}
    if bad:
        rows = sorted(set(np.concatenate(list(bad.values())).tolist()))
        raise DivergenceError(f"segment {segment + 1}: non-finite values in {', '.join(sorted(bad))} of "
                              f"{_describe_rows(table, rows)}; the run stopped (last good checkpoint kept, no "
                              "report): a learning rate too large for the model?")


@jax.jit
def _finite_rows(state) -> jax.Array:
    """[rows] bool: every float of a replication's state is finite (per group, on the device)."""
    def per_group(tree):
        flags = [jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1) for x in jax.tree.leaves(tree)
                 if jnp.issubdtype(x.dtype, jnp.floating)]
        return jnp.all(jnp.stack(flags), axis=0) if flags else None
    return {g: per_group(tree) for g, tree in state.items()}


@dataclass
class RunResult:
    metrics: dict[str, np.ndarray]  # name -> [n_rows, n_segments_done, ...]
    segments_done: int
    manifest: dict

    @property
    def finished(self) -> bool:
        """Every segment done, or stopped early by the run's criterion (should_stop)."""
        return bool(self.manifest["complete"] or self.manifest.get("stopped_by_criterion"))


def git_commit() -> str:
    """HEAD of the checkout, or $IMJAX_GIT_COMMIT (a copy without .git, e.g. on a device machine)."""
    env = os.environ.get("IMJAX_GIT_COMMIT", "")
    if len(env) == 40:
        return env
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=10)
        commit = out.stdout.strip()
        return commit if len(commit) == 40 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict:
    out = {"python": platform.python_version(), "jax": jax.__version__, "numpy": np.__version__}
    import jaxlib

    out["jaxlib"] = jaxlib.__version__
    try:
        import mujoco

        out["mujoco"] = mujoco.__version__
    except ImportError:  # optional at run time for chapter 4
        pass
    return out


def device_description(devices) -> dict:
    return {"platform": devices[0].platform, "count": len(devices),
            "kinds": sorted({getattr(d, "device_kind", str(d)) for d in devices})}


def device_words(description) -> str:
    """'1 × NVIDIA H100 80GB HBM3 (gpu)' from device_description's record."""
    if not isinstance(description, dict):
        return str(description)
    kinds = ", ".join(description.get("kinds", [])) or "unknown"
    return f"{description.get('count', '?')} × {kinds} ({description.get('platform', '?')})"


class SegmentRunner:
    """The compiled init and segment programs of a plan on a device mesh."""

    def __init__(self, plan: Plan, devices=None):
        self.plan = plan
        self.devices = list(devices) if devices is not None else jax.devices()
        n = len(self.devices)
        self.mesh = Mesh(np.array(self.devices), (AXIS,))
        self.sizes = {g: len(idx) for g, idx in plan.groups.items()}
        self.inputs = {g: pad_rows(plan.inputs[g], self.sizes[g], n) for g in plan.groups}
        init_inputs, keys = plan.init_args
        self.init_args = ({g: pad_rows(init_inputs[g], self.sizes[g], n) for g in plan.groups},
                          {g: pad_rows(keys[g], self.sizes[g], n) for g in plan.groups})
        shard = NamedSharding(self.mesh, P(AXIS))
        # from the host: with several processes each takes its devices' rows of the same arrays
        self.inputs = jax.device_put(jax.device_get(self.inputs), shard)
        self.init_args = jax.device_put(jax.device_get(self.init_args), shard)
        self._init = jax.jit(jax.shard_map(plan.init_fn, mesh=self.mesh, in_specs=(P(AXIS), P(AXIS)),
                                           out_specs=P(AXIS), check_vma=False))
        self._segment = jax.jit(
            jax.shard_map(plan.segment_fn, mesh=self.mesh, in_specs=(P(AXIS), P(AXIS), P()),
                          out_specs=(P(AXIS), P(AXIS)), check_vma=False), donate_argnums=0)
        self.compiled = None
        self.compile_seconds = None
        self.shard = shard

    def initial_state(self):
        return self._init(*self.init_args)

    def compile(self, state):
        t0 = time.perf_counter()
        self.compiled = self._segment.lower(state, self.inputs, jnp.int32(0)).compile()
        self.compile_seconds = time.perf_counter() - t0
        return self.compiled

    def segment(self, state, index: int):
        if self.compiled is None:
            self.compile(state)
        return self.compiled(state, self.inputs, jnp.int32(index))

    def check_finite_state(self, state, segment: int) -> None:
        """Refuse a state with NaN or ±inf (checked before a checkpoint is written)."""
        flags = self.rows_of({g: {"finite": f} for g, f in _finite_rows(state).items() if f is not None})
        if "finite" in flags and not flags["finite"].all():
            raise DivergenceError(f"segment {segment + 1}: non-finite values in the state of "
                                  f"{_describe_rows(self.plan.table, np.flatnonzero(~flags['finite']))}; the run "
                                  "stopped (last good checkpoint kept, no report)")

    def rows_of(self, metrics_by_group) -> dict[str, np.ndarray]:
        """Group-wise metrics (padded) -> name -> [n_rows, ...] in table order, on the host."""
        host = distributed.to_host(metrics_by_group)
        out: dict[str, np.ndarray] = {}
        for g, idx in self.plan.groups.items():
            for name, arr in host[g].items():
                arr = np.asarray(arr)[: self.sizes[g]]
                if name not in out:
                    out[name] = np.zeros((self.plan.n_rows,) + arr.shape[1:], arr.dtype)
                out[name][np.asarray(idx)] = arr
        return out


def config_fingerprint(plan: Plan, config_text: str | None) -> str:
    """What a checkpoint must match to be resumed: the plan's table and the config's text (a hash)."""
    h = hashlib.sha256()
    h.update(json.dumps(plan.table, sort_keys=True, default=str).encode())
    h.update((config_text or "").encode())
    return h.hexdigest()[:16]


class CallRecord(NamedTuple):
    """One call of a run: its wall seconds, the devices it ran on (device_words; None where a checkpoint
    written before calls recorded their devices holds none) and the segments done at its end."""
    seconds: float
    device: str | None = None
    segments: int | None = None


def save_checkpoint(path: Path, state, metrics_list: list[dict], segments_done: int, fingerprint: str,
                    calls: list[CallRecord] | None = None):
    """The state (this process's share of it), the metrics of every segment done and, in `calls`, each call
    so far (this one up to now): a call killed later still counts its time and device up to here.
    With several processes the file it replaces is kept as the previous generation."""
    arrays = {f"state_{i}": x for i, x in enumerate(distributed.local_leaves(state))}
    if metrics_list:  # packed without loss, as metrics_compact.npz is (int32 trial records in 1-2 bytes)
        for name in metrics_list[0]:
            parts = store.pack(name, np.stack([m[name] for m in metrics_list], axis=1))
            arrays.update({f"metric_{k}": v for k, v in parts.items()})
    calls = calls or []
    arrays["segments_done"] = np.asarray(segments_done)
    arrays["fingerprint"] = np.asarray(fingerprint)
    arrays["calls_seconds"] = np.asarray([c.seconds for c in calls], np.float64)
    arrays["calls_device"] = np.asarray([c.device or "" for c in calls], np.str_)
    arrays["calls_segments"] = np.asarray([-1 if c.segments is None else c.segments for c in calls], np.int64)
    if distributed.multi() and path.exists():
        os.replace(path, distributed.previous(path))
    io.write_npz(path, arrays)


class Checkpoint(NamedTuple):
    state: Any
    metrics_list: list
    segments_done: int
    calls: list[CallRecord]  # the calls before (the last one up to its last checkpoint)


def checkpoint_segments(path: Path) -> int:
    """The segments a checkpoint file holds (0 where there is none)."""
    if not path.exists():
        return 0
    with np.load(path) as z:
        return int(z["segments_done"])


def find_checkpoint(path: Path) -> Path | None:
    """The checkpoint to resume from: this process's file, or with several processes the generation
    (latest or previous) at the last segment that every process has; None to start afresh."""
    if not distributed.multi():
        return path if path.exists() else None
    held = {f: checkpoint_segments(f) for f in (path, distributed.previous(path)) if f.exists()}
    common = distributed.common_segment(max(held.values(), default=0))
    if common == 0:
        return None
    for f, segments in held.items():
        if segments == common:
            return f
    raise RunDirectoryError(f"{path}: no checkpoint of this process at segment {common}, the last one every "
                            "process has; cannot resume")


def load_checkpoint(path: Path, state_like, fingerprint: str) -> Checkpoint:
    with np.load(path) as z:
        if str(z["fingerprint"]) != fingerprint:
            raise RunDirectoryError(f"{path}: checkpoint belongs to another config; refusing to resume")
        n = jax.tree.structure(state_like).num_leaves
        leaves = [z[f"state_{i}"] for i in range(n)]
        segments_done = int(z["segments_done"])
        metrics = store.unpack({k[len("metric_"):]: z[k] for k in z.files if k.startswith("metric_")})
        metrics_list = [{name: x[:, s] for name, x in metrics.items()} for s in range(segments_done)]
        seconds = z["calls_seconds"].tolist() if "calls_seconds" in z.files else []
        devices = z["calls_device"].tolist() if "calls_device" in z.files else [""] * len(seconds)
        ends = z["calls_segments"].tolist() if "calls_segments" in z.files else [-1] * len(seconds)
    if seconds and ends[-1] < 0:  # an older checkpoint: its last call wrote it, at segments_done
        ends[-1] = segments_done
    calls = [CallRecord(t, d or None, None if e < 0 else e) for t, d, e in zip(seconds, devices, ends)]
    return Checkpoint(distributed.from_local_leaves(state_like, leaves), metrics_list, segments_done, calls)


def _devices_from_manifest(calls: list[CallRecord], run_dir: Path | None) -> list[CallRecord]:
    """Calls from a checkpoint written before calls recorded their devices: the device of the manifest that
    the last finished call wrote (the only record such a run has), named for each of them."""
    manifest = run_dir / "manifest.json" if run_dir is not None else None
    if all(c.device for c in calls) or manifest is None or not manifest.exists():
        return calls
    device = device_words(json.loads(manifest.read_text()).get("device") or {})
    return [c if c.device else c._replace(device=device) for c in calls]


def prepare_run_dir(run_dir: Path, resume: bool, overwrite: bool, config_text: str | None = None,
                    check_only: bool = False) -> None:
    """Refuse to reuse a finished or foreign run directory unless asked; overwrite empties it (the report,
    its figures and every file of the run it replaces go), resume refuses a directory of another config
    before anything in it changes. Either way, temporary files left by a write that was killed go.
    check_only: the refusals alone, nothing changed (every process checks; process 0 then prepares)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirectoryError(f"{run_dir} is a file, not a run directory")
    if run_dir.exists() and any(run_dir.iterdir()):
        if overwrite:
            if not any((run_dir / n).exists() for n in (*store.RUN_FILES, CHECKPOINT, store.METRICS, store.COMPACT)) \
                    and not any(run_dir.glob("checkpoint.p*.npz")):
                raise RunDirectoryError(f"{run_dir} is not a run directory (no config.toml, manifest.json or "
                                        "metrics); refusing to empty it for --overwrite")
            if check_only:
                return
            for entry in run_dir.iterdir():
                shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()
        elif not resume:
            raise RunDirectoryError(f"run directory {run_dir} already exists and is not empty; "
                                    "pass --resume to continue it or --overwrite to replace it")
        elif config_text is not None and (run_dir / "config.toml").exists() \
                and (run_dir / "config.toml").read_text() != config_text:
            raise RunDirectoryError(f"{run_dir} holds a run of another config (its config.toml differs); "
                                    "refusing to resume (pass --overwrite to replace it)")
        if check_only:
            return
        io.remove_temporaries(run_dir)
    if check_only:
        return
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".imjax-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise RunDirectoryError(f"cannot write in run directory {run_dir}: {e.strerror or e}") from None


def run(plan: Plan, run_dir: Path | None = None, *, resume: bool = False, overwrite: bool = False,
        checkpoint_every: int = 20, devices=None, progress: bool = True, config_text: str | None = None,
        max_segments: int | None = None, should_stop: Callable[[dict], bool] | None = None,
        seed: int | None = None, max_seconds: float | None = None) -> RunResult:
    """Run (or resume) a plan segment by segment.

    run_dir None: nothing is written (tests, benchmarks). max_segments: stop after this many
    segments in this call; max_seconds: stop once another segment as long as the longest so far
    would end more than this many seconds after the call began (either way a checkpoint is written
    and the run stays resumable). should_stop(metrics_so_far): early stop.
    """
    t_start = time.perf_counter()
    fingerprint = config_fingerprint(plan, config_text)
    main = distributed.is_main()
    progress = progress and main
    if run_dir is not None:
        run_dir = Path(run_dir)
        prepare_run_dir(run_dir, resume, overwrite, config_text, check_only=True)  # every process refuses alike
        distributed.barrier("imjax-run-dir-checked")
        if main:
            prepare_run_dir(run_dir, resume, overwrite, config_text)
        distributed.barrier("imjax-run-dir-ready")
    runner = SegmentRunner(plan, devices)
    state = runner.initial_state()
    metrics_list: list[dict] = []
    start = 0
    earlier_calls: list[CallRecord] = []
    this_device = device_words(device_description(runner.devices))
    ckpt = distributed.checkpoint_path(run_dir, CHECKPOINT) if run_dir is not None else None
    found = find_checkpoint(ckpt) if resume and ckpt is not None else None
    if found is not None:
        # each leaf placed as the initial state's (on one device, init's outputs come out replicated): the
        # resumed call lowers to the same program, so the compilation cache serves it
        state, metrics_list, start, earlier_calls = load_checkpoint(found, state, fingerprint)
        earlier_calls = _devices_from_manifest(earlier_calls, run_dir)
        if progress:
            print(f"[{plan.name}] resuming from segment {start}/{plan.n_segments}", flush=True)
    if run_dir is not None and config_text is not None and main:
        io.write_text(run_dir / "config.toml", config_text)
    if progress:
        print(f"[{plan.name}] compiling the segment program: {len(plan.groups)} group(s), {plan.n_rows} replications "
              f"on {len(runner.devices)} × {runner.devices[0].platform} (~10-60 s, once per shape) …",
              file=sys.stderr, flush=True)
    runner.compile(state)
    if progress:
        print(f"[{plan.name}] compiled in {runner.compile_seconds:.1f} s", file=sys.stderr, flush=True)
    bar = Progress(plan.name, plan.n_segments, plan.trials_per_segment, plan.n_rows, start, enabled=progress)
    end = plan.n_segments if max_segments is None else min(plan.n_segments, start + max_segments)
    seg = start
    stopped_by_criterion = False
    t_loop = time.perf_counter()
    longest = 0.0
    for seg in range(start, end):
        t_seg = time.perf_counter()
        state, m = runner.segment(state, seg)
        rows = runner.rows_of(m)
        check_finite_metrics(rows, plan.table, seg)
        metrics_list.append(rows)
        done = seg + 1
        now = time.perf_counter()
        longest = max(longest, now - t_seg)
        out_of_time = max_seconds is not None and now - t_start + longest > max_seconds
        bar.update(done, force=done == end or out_of_time)
        if ckpt is not None and (done % checkpoint_every == 0 or done == end or out_of_time):
            runner.check_finite_state(state, seg)
            save_checkpoint(ckpt, state, metrics_list, done, fingerprint,
                            earlier_calls + [CallRecord(time.perf_counter() - t_start, this_device, done)])
        if out_of_time:
            break
        if should_stop is not None and should_stop(stack_metrics(metrics_list)):
            stopped_by_criterion = True
            break
    segments_done = len(metrics_list)
    loop_seconds = time.perf_counter() - t_loop
    metrics = stack_metrics(metrics_list)
    manifest = {
        "experiment": plan.name, "seed": seed, "git_commit": git_commit(), "versions": versions(),
        "device": device_description(runner.devices), "n_replications": plan.n_rows,
        "segments_done": segments_done, "n_segments": plan.n_segments,
        "trials_per_segment": plan.trials_per_segment, "compile_seconds": runner.compile_seconds,
        "segment_loop_seconds_this_call": loop_seconds, "wall_seconds_this_call": time.perf_counter() - t_start,
        "complete": segments_done == plan.n_segments, **({"stopped_by_criterion": True} if stopped_by_criterion else {}),
        "config_fingerprint": fingerprint, "engine": plan.engine,
        **({"xla_flags": os.environ["XLA_FLAGS"]} if os.environ.get("XLA_FLAGS") else {}),  # this call's compiler options
        **({"processes": distributed.processes()} if distributed.multi() else {}),
    }
    if run_dir is not None and main:
        # the calls before this one, as the checkpoint it resumed from counted them (a killed call too)
        calls = earlier_calls + [CallRecord(manifest["wall_seconds_this_call"], this_device, segments_done)]
        manifest["calls"] = [c.seconds for c in calls]
        manifest["wall_seconds_total"] = float(sum(manifest["calls"]))
        manifest["call_devices"] = [c.device for c in calls]  # a run resumed on another device says so
        manifest["call_segments"] = [c.segments for c in calls]
        io.write_npz(run_dir / store.METRICS, metrics)
        io.write_json(run_dir / "replications.json", plan.table)
        io.write_json(run_dir / "manifest.json", manifest)
    return RunResult(metrics, segments_done, manifest)


def stack_metrics(metrics_list: list[dict]) -> dict[str, np.ndarray]:
    if not metrics_list:
        return {}
    return {k: np.stack([m[k] for m in metrics_list], axis=1) for k in metrics_list[0]}

"""The segment loop: sharded over the devices, checkpointed, resumable, with a manifest.

The replication axis of every group is padded to a multiple of the device count and sharded over
a 1-D mesh ("rep") with ``shard_map``: each device runs its own while_loop on its replications,
with no communication inside a segment. Python acts only at segment boundaries. Under
``jax.distributed`` the mesh spans every process's devices (engine/distributed.py): each process
checkpoints its own share, and process 0 writes the run directory.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from imjax.engine import distributed, io, lock, store
from imjax.engine.plan import Plan
from imjax.engine.progress import Progress
from imjax.engine.segment import pad_rows

CHECKPOINT = "checkpoint.npz"
AXIS = "rep"


class RunDirectoryError(RuntimeError):
    """The run directory exists (and neither resume nor overwrite was asked) or does not match."""


class DivergenceError(RuntimeError):
    """A segment produced a non-finite value: the run stops, keeping its last good checkpoint."""


def _ranges(values: list[int]) -> str:
    """'0-3, 7, 9-10' for sorted integers."""
    out, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            out.append(f"{start}" if start == v else f"{start}-{v}")
            start = None
    return ", ".join(out)


def describe_rows(table: list[dict], rows) -> str:
    """Every replication of `rows`, by their table entries: the rows that differ only in `rep` in one
    entry with their reps as ranges, e.g. '3 replication(s): (condition TD, lr_index -1, lr nan; rep 0-2)'."""
    cells: dict[tuple, list[int]] = {}
    for i in rows:
        entry = tuple((k, str(v)) for k, v in table[i].items() if k != "rep")  # (str: NaN equals NaN)
        cells.setdefault(entry, []).append(table[i].get("rep", i))
    shown = "; ".join("(" + ", ".join(f"{k} {v}" for k, v in entry) + (f"; rep {_ranges(sorted(reps))}" if
                                                                       "rep" in table[0] else "") + ")"
                      for entry, reps in cells.items())
    return f"{len(rows)} replication(s): {shown}"


def nonfinite_metric_rows(metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """name -> the rows of each float metric [rows, ...] that hold NaN or ±inf (only metrics with some)."""
    bad = {name: np.flatnonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1))
           for name, a in metrics.items() if a.dtype.kind == "f"}
    return {name: rows for name, rows in bad.items() if len(rows)}


def check_finite(metrics: dict[str, np.ndarray], state_finite: np.ndarray | None, table: list[dict], segment: int,
                 checkpoint_segments: int) -> None:
    """Refuse a segment whose metrics or state hold NaN or ±inf, naming every replication whose metrics or
    state diverged, and the checkpoint that is kept (checkpoint_segments: the segments it holds, 0: none)."""
    bad = nonfinite_metric_rows(metrics)
    where = sorted(bad)
    state_rows = np.flatnonzero(~state_finite) if state_finite is not None else np.zeros(0, int)
    if len(state_rows):
        where.append("the state")
    if not where:
        return
    rows = sorted(set(np.concatenate([*bad.values(), state_rows]).tolist()))
    kept = (f"its checkpoint after segment {checkpoint_segments} is kept" if checkpoint_segments else
            "no checkpoint had been written, so a rerun starts afresh")
    raise DivergenceError(f"segment {segment + 1}: non-finite values in {', '.join(where)} of "
                          f"{describe_rows(table, rows)}; the run stopped, {kept}, no report: a learning rate too "
                          "large for the model?")


def _finite_rows(state) -> dict:
    """group -> [rows] bool: every float of a replication's state is finite (inside the segment program,
    so that every segment is checked at the cost of one reduction)."""
    def per_group(tree):
        flags = [jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1) for x in jax.tree.leaves(tree)
                 if jnp.issubdtype(x.dtype, jnp.floating)]
        return jnp.all(jnp.stack(flags), axis=0) if flags else jnp.ones(jax.tree.leaves(tree)[0].shape[:1], bool)
    return {g: per_group(tree) for g, tree in state.items()}


def _checked(segment_fn):
    """segment_fn with a third output: the rows whose state is finite at the segment's end (_finite_rows)."""
    def segment(states, inputs, index):
        states, metrics = segment_fn(states, inputs, index)
        return states, metrics, _finite_rows(states)
    return segment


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
            jax.shard_map(_checked(plan.segment_fn), mesh=self.mesh, in_specs=(P(AXIS), P(AXIS), P()),
                          out_specs=(P(AXIS), P(AXIS), P(AXIS)), check_vma=False), donate_argnums=0)
        self.compiled = None
        self.last_state_finite = None  # the last segment's _finite_rows (group -> [padded rows] bool)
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
        """(state, metrics) after segment `index`; which rows' state is finite is kept in last_state_finite."""
        if self.compiled is None:
            self.compile(state)
        state, metrics, self.last_state_finite = self.compiled(state, self.inputs, jnp.int32(index))
        return state, metrics

    def state_finite_rows(self) -> np.ndarray | None:
        """[n_rows] bool in table order: the last segment's rows whose state is finite (None before one)."""
        if self.last_state_finite is None:
            return None
        return self.rows_of({g: {"finite": f} for g, f in self.last_state_finite.items()})["finite"]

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


def _unreadable(path: Path, e: Exception) -> RunDirectoryError:
    return RunDirectoryError(f"{path}: cannot be read as a checkpoint ({type(e).__name__}: {e}); truncated or empty? "
                             "--overwrite starts the run afresh")


def checkpoint_segments(path: Path) -> int:
    """The segments a checkpoint file holds (0 where there is none)."""
    if not path.exists():
        return 0
    try:
        with np.load(path) as z:
            return int(z["segments_done"])
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise _unreadable(path, e) from None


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
    """A checkpoint of this config (fingerprint), its state placed as state_like's leaves; a file that is no
    readable checkpoint raises RunDirectoryError naming it."""
    try:
        return _load_checkpoint(path, state_like, fingerprint)
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, store.RunFileError) as e:
        raise _unreadable(path, e) from None


def _load_checkpoint(path: Path, state_like, fingerprint: str) -> Checkpoint:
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


MARKER = ".imjax-run"  # written into every run directory imjax prepares: what --overwrite may empty


def is_imjax_run_dir(run_dir: Path) -> bool:
    """The directory carries imjax's signature: its marker, a manifest that imjax wrote (experiment and
    fingerprint, or a merge's parts) or a checkpoint with its fingerprint (a killed run from before markers)."""
    if (run_dir / MARKER).exists():
        return True
    try:
        manifest = json.loads((run_dir / "manifest.json").read_text())
        if isinstance(manifest, dict) and "experiment" in manifest and (
                "config_fingerprint" in manifest or "merged_from" in manifest):
            return True
    except (OSError, ValueError):
        pass
    for ckpt in [run_dir / CHECKPOINT, *run_dir.glob("checkpoint.p*.npz")]:
        try:
            with np.load(ckpt) as z:
                if "fingerprint" in z.files:
                    return True
        except (OSError, ValueError, EOFError):
            continue
    return False


def imjax_outputs(run_dir: Path) -> list[str]:
    """The names of the entries of a run directory that imjax writes (store.RUN_OUTPUTS and REPORT_OUTPUTS,
    checkpoints, its marker, temporaries); everything else (notes, logs, report_with.toml) is the user's."""
    names = {*store.RUN_OUTPUTS, *store.REPORT_OUTPUTS, CHECKPOINT, MARKER}
    return [e.name for e in run_dir.iterdir() if e.name in names or e.name.endswith(io.TEMPORARY_SUFFIX)
            or (e.name.startswith("checkpoint.") and e.suffix == ".npz")]


def remove_outputs(run_dir: Path, names) -> None:
    """Delete these entries of run_dir (files, or folders such as figures/) where they exist."""
    for name in names:
        entry = run_dir / name
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        elif entry.exists() or entry.is_symlink():
            entry.unlink()


def prepare_run_dir(run_dir: Path, resume: bool, overwrite: bool, config_text: str | None = None,
                    check_only: bool = False) -> None:
    """Refuse to reuse a finished or foreign run directory unless asked; resume refuses a directory of
    another config before anything in it changes; --overwrite is refused for a folder without imjax's
    signature (is_imjax_run_dir) and removes only what imjax wrote there (imjax_outputs: the report, its
    figures and every file of the run it replaces; the user's other files stay). Either way, temporary
    files left by a write that was killed go (the caller holds the directory's lock: engine/lock.py).
    check_only: the refusals alone, nothing changed (run calls it before any compute, then again, not
    check_only, once the new run has compiled)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirectoryError(f"{run_dir} is a file, not a run directory")
    entries = [e for e in run_dir.iterdir() if e.name != lock.LOCK_FILE] if run_dir.exists() else []
    if entries:
        if overwrite:
            if not is_imjax_run_dir(run_dir):
                raise RunDirectoryError(f"{run_dir} is not a run directory written by imjax (no {MARKER}, manifest or "
                                        "checkpoint of imjax's); refusing to empty it for --overwrite")
            if check_only:
                return
            remove_outputs(run_dir, imjax_outputs(run_dir))
        elif not resume:
            raise RunDirectoryError(f"run directory {run_dir} already exists and is not empty; "
                                    "pass --resume to continue it or --overwrite to replace it")
        elif config_text is not None and (run_dir / "config.toml").exists() \
                and (run_dir / "config.toml").read_text(errors="replace") != config_text:
            raise RunDirectoryError(f"{run_dir} holds a run of another config (its config.toml differs); "
                                    "refusing to resume (pass --overwrite to replace it)")
        if check_only:
            return
        io.remove_temporaries(run_dir)
    if check_only:
        return
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        io.write_text(run_dir / MARKER, "A run directory written by imjax (imjax run --overwrite may empty it).\n")
    except OSError as e:
        raise RunDirectoryError(f"cannot write in run directory {run_dir}: {e.strerror or e}") from None


def _check_writable(run_dir: Path) -> None:
    """Refuse, before any compute, a run directory that cannot be created or written."""
    folder = run_dir if run_dir.exists() else next((p for p in run_dir.parents if p.exists()), Path("."))
    if not folder.is_dir():
        raise RunDirectoryError(f"cannot write in run directory {run_dir}: {folder} is a file, not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RunDirectoryError(f"cannot write in run directory {run_dir}: permission denied ({folder})")


def run(plan: Plan, run_dir: Path | None = None, *, resume: bool = False, overwrite: bool = False,
        checkpoint_every: int = 20, devices=None, progress: bool = True, config_text: str | None = None,
        max_segments: int | None = None, should_stop: Callable[[dict], bool] | None = None,
        seed: int | None = None, max_seconds: float | None = None, call_start: float | None = None) -> RunResult:
    """Run (or resume) a plan segment by segment, holding the run directory's lock (engine/lock.py).

    run_dir None: nothing is written (tests, benchmarks). max_segments: stop after this many segments in
    this call; max_seconds: stop (with a checkpoint, resumable) before a segment that, as long as the
    longest so far, followed by the final writes (timed as the last checkpoint's write), would end more
    than this many seconds after call_start (time.perf_counter() when the command began; default: now).
    should_stop(metrics_so_far): early stop. With overwrite the old run's files stay until the new plan
    has compiled; every segment's metrics and state are checked for NaN and ±inf (check_finite).
    """
    t_start = time.perf_counter() if call_start is None else call_start
    holding = lock.hold(run_dir) if run_dir is not None and distributed.is_main() else contextlib.nullcontext()
    if run_dir is not None:
        run_dir = Path(run_dir)
        prepare_run_dir(run_dir, resume, overwrite, config_text, check_only=True)  # before the lock: writes nothing
        _check_writable(run_dir)
    with holding:
        return _run_locked(plan, run_dir, resume and not overwrite, overwrite, checkpoint_every, devices, progress,
                           config_text, max_segments, should_stop, seed, max_seconds, t_start)


def _run_locked(plan, run_dir, resume, overwrite, checkpoint_every, devices, progress, config_text, max_segments,
                should_stop, seed, max_seconds, t_start) -> RunResult:
    commit = git_commit()  # the code this call runs: HEAD as it starts (a checkout may move on during a long run)
    fingerprint = config_fingerprint(plan, config_text)
    main = distributed.is_main()
    progress = progress and main
    if run_dir is not None:
        prepare_run_dir(run_dir, resume, overwrite, config_text, check_only=True)  # every process refuses alike
        distributed.barrier("imjax-run-dir-checked")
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
    if progress:
        print(f"[{plan.name}] compiling the segment program: {len(plan.groups)} group(s), {plan.n_rows} replications "
              f"on {len(runner.devices)} × {runner.devices[0].platform} (~10-60 s, once per shape) …",
              file=sys.stderr, flush=True)
    runner.compile(state)
    if progress:
        print(f"[{plan.name}] compiled in {runner.compile_seconds:.1f} s", file=sys.stderr, flush=True)
    if run_dir is not None:
        if main:  # the old run's files go only now, with the new run ready to start
            prepare_run_dir(run_dir, resume, overwrite, config_text)
            if start < plan.n_segments:  # new segments make an earlier report, scores and figures stale
                remove_outputs(run_dir, (store.COMPACT, *store.REPORT_OUTPUTS))
            if config_text is not None:
                io.write_text(run_dir / "config.toml", config_text)
        distributed.barrier("imjax-run-dir-ready")
    bar = Progress(plan.name, plan.n_segments, plan.trials_per_segment, plan.n_rows, start, enabled=progress)
    end = plan.n_segments if max_segments is None else min(plan.n_segments, start + max_segments)
    seg = start
    stopped_by_criterion = False
    t_loop = time.perf_counter()
    longest = 0.0
    writing = 0.0  # seconds the last checkpoint took to write: the final writes are timed as that
    checkpointed = start if found is not None else 0
    for seg in range(start, end):
        t_seg = time.perf_counter()
        state, m = runner.segment(state, seg)
        rows = runner.rows_of(m)
        check_finite(rows, runner.state_finite_rows(), plan.table, seg, checkpointed)
        metrics_list.append(rows)
        done = seg + 1
        now = time.perf_counter()
        longest = max(longest, now - t_seg)
        out_of_time = max_seconds is not None and now - t_start + longest + 2 * writing > max_seconds
        bar.update(done, force=done == end or out_of_time)
        if ckpt is not None and (done % checkpoint_every == 0 or done == end or out_of_time):
            t_write = time.perf_counter()
            save_checkpoint(ckpt, state, metrics_list, done, fingerprint,
                            earlier_calls + [CallRecord(time.perf_counter() - t_start, this_device, done)])
            writing = time.perf_counter() - t_write
            checkpointed = done
        if out_of_time:
            break
        if should_stop is not None and should_stop(stack_metrics(metrics_list)):
            stopped_by_criterion = True
            break
    segments_done = len(metrics_list)
    loop_seconds = time.perf_counter() - t_loop
    metrics = stack_metrics(metrics_list)
    manifest = {
        "experiment": plan.name, "seed": seed, "git_commit": commit, "versions": versions(),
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

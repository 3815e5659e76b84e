"""One run over several processes (hosts) with ``jax.distributed`` (README.md, "Many hosts").

Every process builds the same plan; the runner's mesh spans every process's devices, and each process
steps the replications on its own devices (the existing shard_map path: no collectives inside a
segment). Between segments the metrics are gathered to every process (``to_host``), so every process
takes the same decisions (early stop, time limit); process 0 alone writes the run directory. Each
process checkpoints its own share of the state (``checkpoint_path``), keeping the previous generation
too, and a resumed run continues from the last segment that every process has (``common_segment``).
With one process every function here is the single-process behaviour.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np


def initialize(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None) -> None:
    """jax.distributed.initialize before any JAX computation. Arguments left None are detected from
    the environment as JAX does (SLURM, Open MPI, Kubernetes, cloud TPU). On CPUs the cross-process
    collectives go through Gloo."""
    if (os.environ.get("JAX_PLATFORMS") or "").split(",")[0] == "cpu":
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)


def multi() -> bool:
    return jax.process_count() > 1


def is_main() -> bool:
    """Process 0: the one that writes the run directory and prints progress."""
    return jax.process_index() == 0


def to_host(tree):
    """Every array of `tree` as a NumPy array on this process: the whole array (gathered from every
    process's devices where it spans several processes)."""
    if not multi():
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def barrier(name: str) -> None:
    """Wait until every process gets here (nothing with one process)."""
    if multi():
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def common_segment(segments: int) -> int:
    """The smallest of every process's `segments` (its own with one process)."""
    if not multi():
        return segments
    from jax.experimental import multihost_utils

    return int(np.min(multihost_utils.process_allgather(np.asarray([segments], np.int64))))


def checkpoint_path(run_dir: Path, single_name: str) -> Path:
    """This process's checkpoint file: `single_name` with one process, else checkpoint.p<i>of<n>.npz."""
    if not multi():
        return Path(run_dir) / single_name
    stem, _, ext = single_name.partition(".")
    return Path(run_dir) / f"{stem}.p{jax.process_index()}of{jax.process_count()}.{ext}"


def previous(path: Path) -> Path:
    """The previous generation of a per-process checkpoint (kept so that a process killed while another
    wrote its newer one still finds a segment every process has)."""
    return path.with_name(path.name.replace(".npz", ".prev.npz"))


def local_leaves(tree) -> list[np.ndarray]:
    """Each array of `tree` as this process's part of it: the whole array with one process, else its
    addressable shards (in the order of this process's devices) stacked on a new first axis."""
    if not multi():
        return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]
    out = []
    for x in jax.tree.leaves(tree):
        shards = sorted(x.addressable_shards, key=lambda s: s.device.id)
        out.append(np.stack([np.asarray(s.data) for s in shards]))
    return out


def from_local_leaves(tree_like, leaves: list[np.ndarray]):
    """The inverse of local_leaves: arrays placed as `tree_like`'s (its shardings and shapes)."""
    like, treedef = jax.tree.flatten(tree_like)
    if not multi():
        return jax.tree.unflatten(treedef, [jax.device_put(v, x.sharding) for v, x in zip(leaves, like)])
    out = []
    for v, x in zip(leaves, like):
        devices = sorted((s.device for s in x.addressable_shards), key=lambda d: d.id)
        out.append(jax.make_array_from_single_device_arrays(
            x.shape, x.sharding, [jax.device_put(part, d) for part, d in zip(v, devices)]))
    return jax.tree.unflatten(treedef, out)


def processes() -> list[dict]:
    """Every process of the run and its devices (for the manifest)."""
    out = {}
    for d in jax.devices():
        p = out.setdefault(d.process_index, {"process": d.process_index, "devices": [], "kinds": set()})
        p["devices"].append(d.id)
        p["kinds"].add(getattr(d, "device_kind", str(d)))
    return [{**p, "kinds": sorted(p["kinds"])} for _, p in sorted(out.items())]

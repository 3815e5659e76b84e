"""A run directory's files, read back, and the compact form of its metrics.

``metrics.npz`` holds every metric array of a run as the segments returned it (large for a full
run, not committed). ``metrics_compact.npz`` holds the arrays a report needs, packed without loss:
integer arrays in the smallest unsigned type that holds them (shifted by their minimum where it is
negative, e.g. −1 for "none"), test success (a mean of n test
trials) as counts of successes, the rest as float32. A report is always written from the
expanded compact arrays, so ``imjax report`` on a fresh clone rebuilds a committed run byte for byte.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from imjax.engine import io

METRICS = "metrics.npz"
COMPACT = "metrics_compact.npz"
RUN_FILES = ("config.toml", "replications.json", "manifest.json")
RUN_OUTPUTS = (*RUN_FILES, METRICS, COMPACT)  # what a run writes (and its checkpoints: engine/runner.py)
# what the experiments' reports write (analysis/): made stale by new segments, removed by --overwrite
REPORT_OUTPUTS = ("report.md", "scores.csv", "stats.json", "curves.csv", "calibration.csv", "layout.json", "figures")


class SavedRun(NamedTuple):
    """What a report reads: the run directory, its config, metrics by name, replication table, manifest,
    and the other runs its report sets beside it (report_with.toml, read by experiments/runs.py)."""

    run_dir: Path
    cfg: Any
    metrics: dict
    table: list
    manifest: dict
    companions: dict = {}


def _fraction_rules(trials: int):
    """How a mean of `trials` 0/1 outcomes may have been computed in float32: XLA multiplies the sum by
    the reciprocal of the count (jnp.mean), NumPy divides."""
    return {"mul": lambda k: k.astype(np.float32) * np.float32(1.0 / trials),
            "div": lambda k: k.astype(np.float32) / np.float32(trials)}


def _smallest_uint(values: np.ndarray):
    top = int(values.max(initial=0))
    return next(t for t in (np.uint8, np.uint16, np.uint32) if top <= np.iinfo(t).max)


def pack(name: str, x: np.ndarray, trials: int | None = None) -> dict[str, np.ndarray]:
    """The compact parts of one metric array (lossless: unpack gives the same array, bit for bit).

    trials: x is a mean of this many 0/1 outcomes (test success): stored as counts when that is exact.
    """
    x = np.asarray(x)
    if x.dtype.kind in "iu" and x.size:
        low = int(x.min())
        if low >= 0:
            return {name: x.astype(_smallest_uint(x)), f"{name}.dtype": np.asarray(x.dtype.str)}
        shifted = x.astype(np.int64) - low
        return {name: shifted.astype(_smallest_uint(shifted)), f"{name}.dtype": np.asarray(x.dtype.str),
                f"{name}.offset": np.asarray(low)}
    if trials is not None and x.dtype == np.float32:
        counts = np.rint(x.astype(np.float64) * trials)
        for rule, decode in _fraction_rules(trials).items():
            k = counts.astype(_smallest_uint(counts))
            if np.array_equal(decode(k), x):
                return {name: k, f"{name}.trials": np.asarray(trials), f"{name}.rule": np.asarray(rule)}
    return {name: x}


def unpack(parts) -> dict[str, np.ndarray]:
    """The metric arrays of compact parts (an npz file or a dict made by pack); parts that pack cannot have
    written raise RunFileError."""
    out = {}
    for name in (k for k in parts if "." not in k):
        x = np.asarray(parts[name])
        if f"{name}.dtype" in parts:
            offset = int(parts[f"{name}.offset"]) if f"{name}.offset" in parts else 0
            x = (x.astype(np.int64) + offset if offset else x).astype(np.dtype(str(parts[f"{name}.dtype"])))
        elif f"{name}.trials" in parts and f"{name}.rule" in parts:
            x = _fraction_rules(int(parts[f"{name}.trials"]))[str(parts[f"{name}.rule"])](x)
        elif x.dtype.kind in "iu":  # pack gives every integer array its .dtype, every count its .trials and .rule
            raise RunFileError(f"compact metric {name!r} is stored as integers without its '{name}.dtype' or "
                               f"'{name}.trials'/'{name}.rule' entries: not written by imjax's pack (truncated?)")
        out[name] = x
    return out


def read_run(run_dir: Path, full: bool = False) -> tuple[dict, str, list, dict]:
    """(metrics, the file they came from, replication table, manifest) of a run directory. The metrics are
    the unpacked metrics_compact.npz where it exists (written once a run has finished, removed when a run
    directory is overwritten), else metrics.npz; full: every metric, from metrics.npz. Every missing
    file is named (config.toml too: the caller reads it)."""
    run_dir = Path(run_dir)
    missing = [n for n in RUN_FILES if not (run_dir / n).exists()]
    source = METRICS if full or not (run_dir / COMPACT).exists() else COMPACT
    if not (run_dir / source).exists():
        missing.insert(0, METRICS if full else f"{METRICS} (or {COMPACT})")
    if missing:
        raise FileNotFoundError(f"{run_dir}: {'; '.join(f'no {n}' for n in missing)} (is this a run directory?)")
    return (read_metrics(run_dir / source), source, _read_json(run_dir / "replications.json"),
            _read_json(run_dir / "manifest.json"))


class RunFileError(ValueError):
    """A run directory's file that cannot be read (truncated, empty, not written by imjax)."""


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    """Every array of a metrics file (unpacked, for metrics_compact.npz); a file that is no readable .npz
    archive of arrays raises RunFileError naming it."""
    try:
        with open(path, "rb") as fh:
            if fh.read(4) != b"PK\x03\x04":
                raise RunFileError(f"{path}: not an .npz archive (empty, truncated or another kind of file)")
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except RunFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise RunFileError(f"{path}: cannot be read as metrics ({type(e).__name__}: {e}); truncated?") from None
    if not arrays:
        raise RunFileError(f"{path}: holds no arrays")
    return unpack(arrays) if Path(path).name == COMPACT else arrays


def _read_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunFileError(f"{path}: not valid JSON ({e}); truncated?") from None


def write_compact(run_dir: Path, parts: dict[str, np.ndarray]) -> None:
    """metrics_compact.npz (compressed) from the parts of pack."""
    io.write_npz(Path(run_dir) / COMPACT, parts, compressed=True)

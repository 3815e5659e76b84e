"""Atomic writes: a temporary file in the same folder, then a rename."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

_UMASK = os.umask(0)
os.umask(_UMASK)


TEMPORARY_SUFFIX = ".imjax-tmp"


def _atomic(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=TEMPORARY_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it 0600; a result file reads like any other
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def remove_temporaries(folder: Path) -> None:
    """Delete the temporary files that writes killed mid-way left in a folder and its subfolders."""
    for tmp in Path(folder).rglob("*" + TEMPORARY_SUFFIX):
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> None:
    _atomic(path, lambda fh: fh.write(text.encode()))


def write_json(path: Path, obj) -> None:
    """Standard JSON: NaN and ±inf (e.g. the learning rate of a condition without a predictor) as null."""
    write_text(path, json.dumps(_finite(obj), indent=2, sort_keys=True, default=_json_default, allow_nan=False) + "\n")


def _finite(o):
    """o with every non-finite float (and NumPy scalar or array of them) as None, for standard JSON."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    return o


def write_csv(path: Path, rows: list[dict], fieldnames: list[str] | None = None) -> None:
    """A CSV table with a header row (fieldnames: default the first row's keys)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fieldnames or list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    write_text(path, buf.getvalue())


def write_figure(path: Path, fig, dpi: int = 120, tight: bool = True) -> None:
    """A matplotlib figure as PNG, written atomically (tight: laid out tight first)."""
    buf = io.BytesIO()
    if tight:
        fig.tight_layout()
    fig.savefig(buf, dpi=dpi, format="png")
    _atomic(path, lambda fh: fh.write(buf.getvalue()))


def write_npz(path: Path, arrays: dict[str, np.ndarray], compressed: bool = False) -> None:
    _atomic(path, lambda fh: (np.savez_compressed if compressed else np.savez)(fh, **arrays))


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")

"""One writer per run directory: an exclusive ``fcntl.flock`` on ``.imjax.lock`` inside it.

`imjax run` (and resume), `imjax report` and `imjax merge` hold it for all they do in the directory; a
second one is refused at once, naming the holder (its pid, host, command and start, which the lock file
holds). The kernel releases a flock when its process dies, so a dead holder's lock is simply taken over.
A process may take the lock of a directory it already holds (a run's report, inside the run): the holds
nest. Temporary files of killed writes are removed only under the lock (engine/runner.prepare_run_dir,
analysis/run_info.output_dirs), so no live writer's file is deleted.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

LOCK_FILE = ".imjax.lock"

_held: set[Path] = set()  # the resolved directories whose lock this process holds


class RunDirectoryBusy(RuntimeError):
    """Another live process holds the run directory's lock."""


class RunDirectoryUnwritable(RuntimeError):
    """The run directory (or its lock file) cannot be made."""


def _holder_text(path: Path) -> str:
    try:
        h = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        h = {}
    if not h:
        return "another process"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(h.get("since", 0)))
    return f"pid {h.get('pid')} on {h.get('host')} ({h.get('command')!r}, since {since})"


@contextlib.contextmanager
def hold(run_dir: Path, create: bool = True):
    """Hold run_dir's lock for the block (create: make the directory first; else a missing directory is
    left to the caller to report, unlocked). Raises RunDirectoryBusy naming the holder."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        if not create or run_dir.exists():
            yield
            return
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunDirectoryUnwritable(f"cannot write in run directory {run_dir}: {e.strerror or e}") from None
    key = run_dir.resolve()
    if key in _held:  # held further out in this process: the outer hold releases it
        yield
        return
    path = run_dir / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as e:
        raise RunDirectoryUnwritable(f"cannot write in run directory {run_dir}: {e.strerror or e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RunDirectoryBusy(f"{run_dir} is in use by {_holder_text(path)}; wait for it to end "
                               "(one imjax run, report or merge at a time per run directory)") from None
    try:
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv), "since": time.time()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)
        _held.add(key)
        yield
    finally:
        _held.discard(key)
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

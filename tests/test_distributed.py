"""One run over several processes (engine/distributed.py, issue 18), on CI's CPU: 2 local processes × 2
forced host devices each, killed mid-run (SIGKILL) and restarted with --resume, end with the same arrays,
bit for bit, as 1 process × 4 devices uninterrupted, on a small chapter-4 config; process 0 alone writes the
run directory, whose manifest names every process and device."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from imjax.engine import store

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"conditions": ["RND"], "replications_no_predictor": 8, "protocol.trials_per_segment": 10, "protocol.trials": 100,
         "protocol.test_trials_per_task": 2, "engine.checkpoint_every": 1}  # (trials_per_segment before trials: each
# override is checked as it comes)
SEGMENTS = 10


def _config(tmp_path: Path) -> Path:
    """configs/ch4_smoke.toml made small: the random selector × 8 replications (2 per device), 10 segments
    of 10 trials, a checkpoint after each."""
    from imjax.config import dumps_toml, to_dict
    from imjax.engine import io
    from imjax.experiments import registry

    cfg = registry.load_config(ROOT / "configs/ch4_smoke.toml", SMALL)
    path = tmp_path / "small.toml"
    io.write_text(path, dumps_toml(to_dict(cfg)))
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}".strip()
    return {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}


def _imjax(*args) -> list[str]:
    return [sys.executable, "-m", "imjax", "run", *map(str, args), "--no-progress", "--no-report"]


def _launch(config: Path, out: Path, port: int, *extra) -> list[subprocess.Popen]:
    return [subprocess.Popen(_imjax(config, "--out", out, "--distributed", "--coordinator", f"localhost:{port}",
                                    "--num-processes", 2, "--process-id", i, *extra),
                             env=_env(2), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for i in range(2)]


def _wait(procs, timeout=400) -> None:
    for p in procs:
        out, _ = p.communicate(timeout=timeout)
        assert p.returncode == 0, out[-4000:]


def _metrics(run_dir: Path) -> dict:
    return store.read_metrics(run_dir / store.METRICS)


def test_two_processes_killed_and_resumed_equal_one_process(tmp_path):
    config = _config(tmp_path)
    one = subprocess.run(_imjax(config, "--out", tmp_path / "one"), env=_env(4), cwd=ROOT, capture_output=True,
                         text=True, timeout=400)
    assert one.returncode == 0, one.stdout[-3000:] + one.stderr[-3000:]
    # kill process 1 once it has checkpointed twice (the job dies with it), then resume the whole job
    run_dir = tmp_path / "killed"
    procs = _launch(config, run_dir, _free_port())
    mine = run_dir / "checkpoint.p1of2.npz"
    deadline = time.time() + 300
    while time.time() < deadline and not (mine.exists() and (run_dir / "checkpoint.p1of2.prev.npz").exists()):
        time.sleep(0.01)
    assert mine.exists(), procs[1].communicate()[0][-3000:]
    procs[1].send_signal(signal.SIGKILL)
    procs[0].send_signal(signal.SIGKILL)
    for p in procs:
        p.wait(timeout=60)
    with np.load(mine) as z:
        assert int(z["segments_done"]) < SEGMENTS  # killed mid-run
    assert not (run_dir / "manifest.json").exists()
    # as if process 0 had died while writing its newest checkpoint: it has only the generation before, so
    # process 1 must go back to that one too (the last segment both have). The kill may itself have caught
    # process 0 between its two files (the newest not yet written): that is the same case.
    newest, before = run_dir / "checkpoint.p0of2.npz", run_dir / "checkpoint.p0of2.prev.npz"
    if newest.exists() and before.exists():
        os.replace(before, newest)
    _wait(_launch(config, run_dir, _free_port(), "--resume"))
    a, c = _metrics(tmp_path / "one"), _metrics(run_dir)
    assert a.keys() == c.keys() and a["test_success"].shape[:2] == (8, SEGMENTS)
    for name in a:
        np.testing.assert_array_equal(a[name], c[name], err_msg=name)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert len(manifest["calls"]) == 2  # resumed from a checkpoint of the killed call, not started afresh
    assert manifest["device"]["count"] == 4 and manifest["complete"]
    assert [(p["process"], len(p["devices"])) for p in manifest["processes"]] == [(0, 2), (1, 2)]
    files = {f.name for f in run_dir.iterdir()}
    assert {"checkpoint.p0of2.npz", "checkpoint.p1of2.npz", "config.toml", "metrics_compact.npz"} <= files
    assert "checkpoint.npz" not in files

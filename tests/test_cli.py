"""End to end through the command line: run, report, sweep, resume, refusal to overwrite."""

import json
import subprocess
import sys

TINY = """experiment = "ch4"
seed = 3
conditions = ["PEI-TP", "RND"]
replications = 2
replications_no_predictor = 2
[protocol]
trials = 100
trials_per_segment = 50
test_trials_per_task = 4
[predictor]
lrs = [0.05]
"""


def imjax(*args, cwd):
    return subprocess.run([sys.executable, "-m", "imjax", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_run_report_sweep(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    r = imjax("run", cfg, "--out", out, "--max-segments", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "segment 1/2" in r.stderr and "--resume" in r.stdout
    r = imjax("run", cfg, "--out", out, cwd=tmp_path)
    assert r.returncode == 2 and "already exists" in r.stderr
    r = imjax("run", cfg, "--out", out, "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "resuming from segment 1/2" in r.stdout and "| rank | condition" in r.stdout
    for name in ("config.toml", "manifest.json", "metrics.npz", "scores.csv", "stats.json", "report.md",
                 "figures/ranking.png", "figures/curves_best_lr.png", "figures/trials_to_95_by_condition.png"):
        assert (out / name).exists(), name
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["seed"] == 3 and len(manifest["calls"]) == 2
    assert {"jax", "numpy", "python"} <= set(manifest["versions"])
    (out / "report.md").unlink()
    r = imjax("report", out, cwd=tmp_path)
    assert r.returncode == 0 and (out / "report.md").exists()
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "tiny.toml"\n[axes]\nreplications = 1\npredictor.lrs = [0.1]\n')
    r = imjax("sweep", sweep, "--out", tmp_path / "sw", "--no-report", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(json.loads((tmp_path / "sw" / "replications.json").read_text())) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "tiny.toml"\n[axes]\npredictor.lr = [0.1]\n')
    r = imjax("sweep", bad, cwd=tmp_path)
    assert r.returncode == 2 and "unknown key predictor.lr" in r.stderr
    r = imjax("report", tmp_path / "nothing", cwd=tmp_path)
    assert r.returncode == 2 and "no metrics.npz" in r.stderr

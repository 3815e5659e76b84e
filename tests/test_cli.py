"""End to end through the command line: run, report, sweep, resume, refusal to overwrite."""

import json
import shutil
import subprocess
import sys

from imjax.cli import main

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


def test_merge_of_parts_equals_the_whole_run(tmp_path, monkeypatch, capsys):
    import numpy as np

    whole = TINY.replace('conditions = ["PEI-TP", "RND"]', 'conditions = ["PEI-TP", "PE-SP", "RND"]')
    parts = {"whole": whole, "a": TINY.replace('["PEI-TP", "RND"]', '["PEI-TP"]'),
             "b": TINY.replace('["PEI-TP", "RND"]', '["PE-SP", "RND"]')}
    for name, text in parts.items():
        (tmp_path / f"{name}.toml").write_text(text)
        r = imjax("run", f"{name}.toml", "--out", name, "--no-report", "--no-progress", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    r = imjax("merge", "a", "b", "--out", "merged", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "whole" / "metrics.npz") as w, np.load(tmp_path / "merged" / "metrics.npz") as m:
        assert sorted(w.files) == sorted(m.files)
        for k in w.files:
            np.testing.assert_array_equal(w[k], m[k], err_msg=k)
    assert (json.loads((tmp_path / "merged" / "replications.json").read_text())
            == json.loads((tmp_path / "whole" / "replications.json").read_text()))
    r = imjax("report", "merged", cwd=tmp_path)
    assert r.returncode == 0 and "| rank | condition" in r.stdout, r.stderr
    # a run of RND under another seed: run b's directory with its config changed (merge reads the configs first)
    shutil.copytree(tmp_path / "b", tmp_path / "c")
    config = tmp_path / "c" / "config.toml"
    config.write_text(config.read_text().replace("seed = 3", "seed = 4"))
    monkeypatch.chdir(tmp_path)
    for args, message in ((("a", "b", "--out", "merged"), "already exists"),
                          (("a", "whole", "--out", "m2"), "condition PEI-TP is already in another run"),
                          (("a", "c", "--out", "m3"), "differs from"),
                          (("a", "nowhere", "--out", "m4"), "no config.toml")):
        assert main(["merge", *args]) == 2, args  # in this process: the refusals come before any compute
        assert message in capsys.readouterr().err, args

"""End to end through the command line: run, report, sweep, resume, refusal to overwrite."""

import json
import shutil
import subprocess
import sys

import pytest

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
[engine]
grouping = "single"
"""
# one group (one program copy) per run: the command line's behaviour does not depend on the grouping, and a
# single group compiles in less than half the time of one per family


def imjax(*args, cwd):
    """`python -m imjax ARGS` in a fresh process: the real entry point."""
    return subprocess.run([sys.executable, "-m", "imjax", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def cli(capsys, *args):
    """The command line in this process (no interpreter start-up; compiled programs come from the
    session's cache): (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_entry_point_lists_the_experiments_and_refuses_a_bad_config(tmp_path):
    r = imjax("list", cwd=tmp_path)
    assert r.returncode == 0 and "ch4" in r.stdout and "ch5" in r.stdout and "ch4_calibration" in r.stdout, r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("seed = 3", "seed = -1"))
    r = imjax("run", bad, cwd=tmp_path)
    assert r.returncode == 2 and "imjax: error: seed: -1 is out of range" in r.stderr


def test_run_report_sweep(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    code, stdout, stderr = cli(capsys, "run", cfg, "--out", out, "--max-segments", "1")
    assert code == 0, stderr
    assert "segment 1/2" in stderr and "--resume" in stdout
    assert stderr.index("compiling the segment program") < stderr.index("compiled in") < stderr.index("segment 1/2")
    code, _, stderr = cli(capsys, "run", cfg, "--out", out)
    assert code == 2 and "already exists" in stderr
    code, stdout, stderr = cli(capsys, "run", cfg, "--out", out, "--resume")
    assert code == 0, stderr
    assert "resuming from segment 1/2" in stdout and "| rank | condition" in stdout
    for name in ("config.toml", "manifest.json", "metrics.npz", "metrics_compact.npz", "scores.csv", "stats.json",
                 "report.md", "figures/ranking.png", "figures/curves_best_lr_PEI.png", "figures/curves_best_lr_TD_RND.png",
                 "figures/trials_to_95_by_condition.png",
                 "figures/study_pooled_by_family.png"):
        assert (out / name).exists(), name
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["seed"] == 3 and len(manifest["calls"]) == 2
    assert {"jax", "numpy", "python"} <= set(manifest["versions"])
    report = (out / "report.md").read_text()
    assert "## The study's analysis: every learning rate pooled" in report and "## Best η chosen on replication 0," in report
    stats = json.loads((out / "stats.json").read_text())["studys_analysis"]
    assert set(stats["pooled_family_tests"]) == {"PEI"} and stats["held_out"]["chosen_on_reps_below"] == 1
    (out / "report.md").unlink()
    code, _, _ = cli(capsys, "report", out)
    assert code == 0 and (out / "report.md").read_text() == report
    # without metrics.npz the committed compact metrics give the same report, byte for byte
    (out / "metrics.npz").unlink()
    (out / "report.md").unlink()
    code, _, stderr = cli(capsys, "report", out)
    assert code == 0 and (out / "report.md").read_text() == report, stderr
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "tiny.toml"\n[axes]\nreplications = 1\npredictor.lrs = [0.1]\n')
    code, _, stderr = cli(capsys, "sweep", sweep, "--out", tmp_path / "sw", "--no-report")
    assert code == 0, stderr
    assert len(json.loads((tmp_path / "sw" / "replications.json").read_text())) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "tiny.toml"\n[axes]\npredictor.lr = [0.1]\n')
    code, _, stderr = cli(capsys, "sweep", bad)
    assert code == 2 and "unknown key predictor.lr" in stderr
    code, _, stderr = cli(capsys, "report", tmp_path / "nothing")
    assert code == 2 and "no metrics.npz" in stderr


def test_merge_of_parts_equals_the_whole_run(tmp_path, monkeypatch, capsys):
    import numpy as np

    monkeypatch.chdir(tmp_path)
    whole = TINY.replace('conditions = ["PEI-TP", "RND"]', 'conditions = ["PEI-TP", "PE-SP", "RND"]')
    parts = {"whole": whole, "a": TINY.replace('["PEI-TP", "RND"]', '["PEI-TP"]'),
             "b": TINY.replace('["PEI-TP", "RND"]', '["PE-SP", "RND"]')}
    for name, text in parts.items():
        (tmp_path / f"{name}.toml").write_text(text)
        code, _, stderr = cli(capsys, "run", f"{name}.toml", "--out", name, "--no-report", "--no-progress")
        assert code == 0, stderr
    code, _, stderr = cli(capsys, "merge", "a", "b", "--out", "merged")
    assert code == 0, stderr
    with np.load(tmp_path / "whole" / "metrics.npz") as w, np.load(tmp_path / "merged" / "metrics.npz") as m:
        assert sorted(w.files) == sorted(m.files)
        for k in w.files:
            np.testing.assert_array_equal(w[k], m[k], err_msg=k)
    assert (json.loads((tmp_path / "merged" / "replications.json").read_text())
            == json.loads((tmp_path / "whole" / "replications.json").read_text()))
    code, stdout, stderr = cli(capsys, "report", "merged")
    assert code == 0 and "| rank | condition" in stdout, stderr
    # a run of RND under another seed: run b's directory with its config changed (merge reads the configs first)
    shutil.copytree(tmp_path / "b", tmp_path / "c")
    config = tmp_path / "c" / "config.toml"
    config.write_text(config.read_text().replace("seed = 3", "seed = 4"))
    for args, message in ((("a", "b", "--out", "merged"), "already exists"),
                          (("a", "whole", "--out", "m2"), "condition PEI-TP is already in another run"),
                          (("a", "c", "--out", "m3"), "differs from"),
                          (("a", "nowhere", "--out", "m4"), "no config.toml")):
        assert main(["merge", *args]) == 2, args  # in this process: the refusals come before any compute
        assert message in capsys.readouterr().err, args


def test_bad_stop_options_are_refused_before_any_compute(tmp_path, capsys):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    for option, value, message in (("--max-segments", "0", "must be 1 or more, got 0"),
                                   ("--max-segments", "-3", "must be 1 or more, got -3"),
                                   ("--max-seconds", "-1", "must be 0 or more seconds, got -1")):
        with pytest.raises(SystemExit) as exit_info:
            main(["run", str(cfg), "--out", str(tmp_path / "r"), option, value])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
        assert not (tmp_path / "r").exists()  # nothing was written


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished TINY run directory (with its report)."""
    folder = tmp_path_factory.mktemp("finished")
    (folder / "tiny.toml").write_text(TINY)
    assert main(["run", str(folder / "tiny.toml"), "--out", str(folder / "run"), "--no-progress"]) == 0
    return folder / "run"


def test_overwrite_without_report_leaves_nothing_of_the_old_run(finished_run, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    code, _, stderr = cli(capsys, "run", finished_run.parent / "tiny.toml", "--out", run_dir, "--overwrite",
                          "--no-report", "--max-segments", "1", "--no-progress")
    assert code == 0, stderr
    assert sorted(p.name for p in run_dir.iterdir()) == [".imjax-run", ".imjax.lock", "checkpoint.npz", "config.toml",
                                                          "manifest.json", "metrics.npz", "replications.json"]


def test_unreadable_metrics_and_unwritable_outputs_get_one_line_errors(finished_run, tmp_path, capsys):
    """Each bad input: exit code 2 and one `imjax: error:` line naming the problem, no traceback."""
    import numpy as np

    def refused(*args):
        code, _, stderr = cli(capsys, *args)
        assert code == 2 and stderr.startswith("imjax: error: ") and stderr.count("\n") == 1, stderr
        return stderr

    compact = finished_run / "metrics_compact.npz"
    cases = {"truncated": compact.read_bytes()[:200], "empty": b"",
             "foreign": None, "key-less": None, "wrong shape": None}
    for case, content in cases.items():
        run_dir = tmp_path / case.replace(" ", "_")
        shutil.copytree(finished_run, run_dir)
        (run_dir / "metrics.npz").unlink()
        target = run_dir / "metrics_compact.npz"
        if case == "foreign":
            np.save(target.with_suffix(".npy"), np.arange(3))
            target.with_suffix(".npy").rename(target)
        elif case == "key-less":  # the test success is missing
            with np.load(compact) as z:
                np.savez(target, **{k: z[k] for k in z.files if not k.startswith("test_success")})
        elif case == "wrong shape":
            with np.load(compact) as z:
                np.savez(target, **{k: (z[k][:, :1] if z[k].ndim >= 2 else z[k]) for k in z.files})
        else:
            target.write_bytes(content)
        message = refused("report", run_dir)
        expected = {"truncated": "cannot be read as metrics", "empty": "not an .npz archive",
                    "foreign": "not an .npz archive", "key-less": "no metric 'test_success'",
                    "wrong shape": "expected (4 replications, 2 segments"}[case]
        assert expected in message, (case, message)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert "is a file, not a run directory" in refused("run", finished_run.parent / "tiny.toml", "--out", blocker)
    assert "cannot write in run directory" in refused("run", finished_run.parent / "tiny.toml", "--out",
                                                      blocker / "sub")


def test_run_files_that_are_no_run_files_get_one_line_errors(finished_run, tmp_path, capsys):
    """manifest.json = [], NaN or inf in any metric of metrics.npz (prediction_mean too, which the compact form
    leaves out), a compact test success without its .trials/.rule entries, and a truncated or empty checkpoint
    on --resume: exit code 2 and one `imjax: error:` line each."""
    import numpy as np

    def refused(*args):
        code, _, stderr = cli(capsys, *args)
        assert code == 2 and stderr.startswith("imjax: error: ") and stderr.count("\n") == 1, stderr
        return stderr

    def copy(name):
        shutil.copytree(finished_run, tmp_path / name)
        return tmp_path / name

    d = copy("list_manifest")
    (d / "manifest.json").write_text("[]")
    assert "not a manifest written by imjax" in refused("report", d)
    for metric in ("test_success", "prediction_mean"):
        d = copy(f"nan_{metric}")
        (d / "metrics_compact.npz").unlink()
        with np.load(d / "metrics.npz") as z:
            arrays = {k: z[k] for k in z.files}
        arrays[metric] = arrays[metric].copy()
        arrays[metric].flat[0] = np.nan
        np.savez(d / "metrics.npz", **arrays)
        assert f"non-finite values (NaN or ±inf) in {metric}" in refused("report", d)
    d = copy("no_rule")
    (d / "metrics.npz").unlink()
    with np.load(finished_run / "metrics_compact.npz") as z:
        np.savez(d / "metrics_compact.npz", **{k: z[k] for k in z.files if k not in ("test_success.trials",
                                                                                     "test_success.rule")})
    assert "'test_success' is stored as integers without" in refused("report", d)
    for case, content in (("truncated", (finished_run / "metrics.npz").read_bytes()[:300]), ("empty", b"")):
        d = tmp_path / f"ckpt_{case}"
        assert main(["run", str(finished_run.parent / "tiny.toml"), "--out", str(d), "--max-segments", "1",
                     "--no-progress"]) == 0
        (d / "checkpoint.npz").write_bytes(content)
        capsys.readouterr()
        assert "cannot be read as a checkpoint" in refused("run", finished_run.parent / "tiny.toml", "--out", d,
                                                           "--resume", "--no-progress")


def test_a_resumed_run_leaves_no_stale_report_and_writes_standard_json(finished_run, tmp_path, capsys):
    """A partial run's report goes once the run resumes (here with --no-report); replications.json writes
    null, not NaN, for TD/RND's learning rate; merge refuses an --out that is one of its inputs."""
    tiny = finished_run.parent / "tiny.toml"
    d = tmp_path / "r"
    assert main(["run", str(tiny), "--out", str(d), "--max-segments", "1", "--no-progress"]) == 0
    assert main(["report", str(d)]) == 0 and (d / "report.md").exists()  # a report of the partial run
    assert main(["run", str(tiny), "--out", str(d), "--resume", "--no-report", "--no-progress"]) == 0
    assert not any((d / n).exists() for n in ("report.md", "scores.csv", "stats.json", "figures"))
    text = (d / "replications.json").read_text()
    assert "NaN" not in text and json.loads(text)[-1]["lr"] is None  # RND has no learning rate
    capsys.readouterr()
    assert main(["merge", str(d), str(finished_run), "--out", str(d), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "is one of the runs to merge" in err and "--out" in err and (d / "metrics.npz").exists()


def test_one_writer_per_run_directory_between_two_processes(finished_run, tmp_path, capsys):
    """While another live process holds a run directory (a real process in imjax's lock), run, resume,
    --overwrite, report and merge into it are refused with one line naming the holder, and nothing in it
    changes, its temporary files included; killed with SIGKILL, its lock is taken over."""
    import os
    import signal
    import time

    d = tmp_path / "run"
    shutil.copytree(finished_run, d)
    (d / ".report.md.x.imjax-tmp").write_text("a live writer's")
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom imjax.engine import lock\n"
                               "with lock.hold(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(120)", str(d)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
        tiny = str(finished_run.parent / "tiny.toml")
        twin = tmp_path / "twin"  # the same run again: merged with --replace, its rows replace the first's
        shutil.copytree(finished_run, twin)
        for args in (("run", tiny, "--out", d, "--resume"), ("run", tiny, "--out", d, "--overwrite"),
                     ("report", d), ("merge", finished_run, twin, "--out", d, "--overwrite", "--replace")):
            code, _, err = cli(capsys, *args)
            assert code == 2 and f"is in use by pid {holder.pid}" in err and err.count("\n") == 1, (args, err)
        assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    time.sleep(0.1)
    code, _, err = cli(capsys, "report", d)
    assert code == 0, err
    assert not (d / ".report.md.x.imjax-tmp").exists()  # removed under the lock, once no writer lived


def test_help_lists_every_command_and_bench_and_the_readme_agrees():
    from pathlib import Path

    from imjax.bench import BENCHES
    from imjax.cli import _parser

    parser = _parser()
    top = parser.format_help()
    commands = parser._subparsers._group_actions[0].choices
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for name, sub in commands.items():
        assert f"    {name} " in top, name
        assert f"`imjax {name}" in readme, f"README has no row for imjax {name}"
        for action in sub._actions:  # every argument says what it is
            assert action.help, (name, action.dest)
    for bench in BENCHES:
        assert bench in top.split("benches (imjax bench NAME):")[1], bench
        assert f"`imjax bench {bench}" in readme, f"README has no row for imjax bench {bench}"

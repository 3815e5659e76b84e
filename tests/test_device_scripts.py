"""The device-session shell scripts (scripts/device/): land_runs.sh lands what full_runs.sh returns (whole
or in pieces, complete or stopped by its criterion), leaves a resumable run's unfinished pieces alone and makes
exp. 1's companion a column of exp. 1's report; park_results.sh moves the committed results' large files out of
the tree and back; keep_unfinished.sh keeps an unfinished run across sessions; pick_speed.py picks a GPU run's
speed settings from a bench of the same call."""

import json
import shutil
import subprocess
import tarfile
import tomllib
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts" / "device"
pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def _run_dir(root: Path, name: str, **manifest) -> Path:
    d = root / name
    d.mkdir(parents=True)
    (d / "manifest.json").write_text(json.dumps({"complete": False, **manifest}, indent=2))
    for f in ("config.toml", "replications.json", "metrics_compact.npz"):
        (d / f).write_text(f"{name} {f}")
    return d


def _tar(src: Path, out: Path) -> None:
    with tarfile.open(out, "w:gz") as t:
        t.add(src, arcname=src.name)


def test_land_runs_lands_finished_runs_and_skips_unfinished_pieces(tmp_path):
    made, back = tmp_path / "made", tmp_path / "back"
    back.mkdir()
    _tar(_run_dir(made, "ch5_calibration", stopped_by_criterion=True), back / "ch5_calibration_done.tgz")
    _tar(_run_dir(made, "ch3_full"), back / "ch3_full.tgz")  # a resumable run's unfinished piece
    full = _run_dir(made, "ch5_full", complete=True)
    (full / "figures").mkdir()
    (full / "figures" / "scene_eye.png").write_bytes(b"")  # its renders came with it: land_runs.sh draws none
    _tar(full, back / "whole.tgz")
    data = (back / "whole.tgz").read_bytes()  # in pieces, as files come back up to 16 MiB each
    (back / "whole.tgz").unlink()
    (back / "ch5_full_done.tgz.part-aa").write_bytes(data[:100])
    (back / "ch5_full_done.tgz.part-ab").write_bytes(data[100:])
    repo = tmp_path / "repo"
    repo.mkdir()
    r = subprocess.run(["bash", str(SCRIPTS / "land_runs.sh"), str(back)], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (repo / "results" / "ch5_calibration" / "config.toml").read_text() == "ch5_calibration config.toml"
    assert (repo / "results" / "ch5" / "ch5_full" / "metrics_compact.npz").read_text() == "ch5_full metrics_compact.npz"
    assert not (repo / "results" / "ch3").exists()
    assert not (repo / "results" / "ch5" / "ch5_full" / "report_with.toml").exists()  # layout B has not landed

    _tar(_run_dir(made, "ch5_full_layout_b", complete=False), back / "ch5_full_layout_b_done.tgz")
    r = subprocess.run(["bash", str(SCRIPTS / "land_runs.sh"), str(back)], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 1 and "run not complete" in r.stderr


def test_park_results_moves_committed_results_but_configs_out_and_back_and_notes_the_commit(tmp_path):
    repo = tmp_path / "repo"
    (repo / "results" / "run" / "figures").mkdir(parents=True)
    big, small = repo / "results" / "run" / "metrics_compact.npz", repo / "results" / "run" / "figures" / "a.png"
    config = repo / "results" / "run" / "config.toml"  # full_runs.sh reads the committed runs' configs
    big.write_bytes(b"\0" * 5_000_001)
    small.write_text("figure")
    config.write_text("experiment = 'ch4'")
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run(git + ["init", "-q"], cwd=repo, check=True)
    subprocess.run(git + ["add", "."], cwd=repo, check=True)
    subprocess.run(git + ["commit", "-q", "-m", "results"], cwd=repo, check=True)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True).stdout
    store = tmp_path / "parked"
    env = {"PATH": "/usr/bin:/bin", "IMJAX_PARK_STORE": str(store)}
    r = subprocess.run(["bash", str(SCRIPTS / "park_results.sh"), "park"], cwd=repo, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert not big.exists() and not small.exists() and config.exists()
    parked = store / "results" / "run"
    assert (parked / "metrics_compact.npz").exists() and (parked / "figures" / "a.png").exists()
    assert (repo / ".carry" / "commit").read_text() == head  # the commit full_runs.sh records on the device
    r = subprocess.run(["bash", str(SCRIPTS / "park_results.sh"), "restore"], cwd=repo, capture_output=True, text=True,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert big.stat().st_size == 5_000_001 and small.read_text() == "figure" and not store.exists()


def test_keep_unfinished_saves_a_run_in_pieces_and_loads_it_back(tmp_path):
    """keep_unfinished.sh: an unfinished run (runs/ is ignored) is kept under results/unfinished/ for the next
    session's checkout, without metrics.npz; load rebuilds runs/NAME and the .carry pieces full_runs.sh reads."""
    repo = tmp_path / "repo"
    run = repo / "runs" / "exp"
    run.mkdir(parents=True)
    (run / "checkpoint.npz").write_bytes(bytes(range(256)) * 100)
    (run / "metrics.npz").write_text("the checkpoint holds these too")
    (run / "config.toml").write_text("experiment = 'ch6'")
    script = ["bash", str(SCRIPTS / "keep_unfinished.sh")]
    r = subprocess.run(script + ["load", "exp"], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 1 and "no pieces kept" in r.stderr
    r = subprocess.run(script + ["save", "exp"], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert [p.name for p in (repo / "results" / "unfinished" / "exp").iterdir()] == ["exp.tgz.part-aa"]
    shutil.rmtree(repo / "runs")
    r = subprocess.run(script + ["load", "exp"], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (run / "checkpoint.npz").read_bytes() == bytes(range(256)) * 100
    assert (run / "config.toml").exists() and not (run / "metrics.npz").exists()
    assert (repo / ".carry" / "exp.tgz.part-aa").read_bytes() == \
        (repo / "results" / "unfinished" / "exp" / "exp.tgz.part-aa").read_bytes()
    (run / "checkpoint.npz").write_bytes(b"a later segment")  # not replaced by the older pieces
    r = subprocess.run(script + ["load", "exp"], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 1 and "runs/exp exists" in r.stderr
    assert (run / "checkpoint.npz").read_bytes() == b"a later segment"
    r = subprocess.run(script + ["save", "other"], cwd=repo, capture_output=True, text=True)
    assert r.returncode == 1 and "runs/other/checkpoint.npz: no such file" in r.stderr


def _bench(path: Path, rows) -> Path:
    path.write_text(json.dumps({"training": [
        {"setting": s, "kinematics": k, "sequential_step_seconds": us * 1e-6, "same_arrays_as_earlier_xla_step": same}
        for s, k, us, same in rows]}))
    return path


def test_pick_speed_takes_the_fastest_kernel_row_with_mjx_and_the_same_arrays(tmp_path):
    """scripts/device/pick_speed.py: among the Pallas rows with MJX's kinematics whose arrays equal the XLA step's,
    the fastest, with its file's XLA_FLAGS; the closed form, a row with other arrays and the XLA step are never
    picked; with no file, the kernel's defaults."""
    plain = _bench(tmp_path / "plain.json", [("earlier XLA step", "mjx", 10.0, True),
                                              ("Pallas step kernel", "mjx", 50.0, True),
                                              ("Pallas step kernel, 4 steps per iteration", "mjx", 44.0, True),
                                              ("Pallas step kernel, closed-form kinematics", "closed_form", 30.0, True),
                                              ("Pallas step kernel, closed form, 4 steps/iteration", "closed_form", 25.0,
                                               True)])
    flagged = _bench(tmp_path / "cb.json", [("Pallas step kernel", "mjx", 46.0, True),
                                             ("Pallas step kernel, 4 steps per iteration", "mjx", 40.0, False)])

    def pick(*args):
        r = subprocess.run(["python3", str(SCRIPTS / "pick_speed.py"), *args], capture_output=True, text=True, check=True)
        return r.stdout.split()

    assert pick(str(plain)) == ["4", "-"]
    assert pick(str(plain), f"{flagged}=--xla_a=B,C") == ["4", "-"]  # the flagged 40 µs row changed the arrays
    faster = _bench(tmp_path / "cb2.json", [("Pallas step kernel", "mjx", 43.0, True)])
    assert pick(str(plain), f"{faster}=--xla_a=B,C") == ["1", "--xla_a=B,C"]
    assert pick(str(tmp_path / "missing.json")) == ["1", "-"]


def test_land_runs_adds_exp1s_companion_to_exp1s_report_once(tmp_path):
    """Exp. 1's pei_mode = "positive" companion lands in results/ch6 and becomes a column of exp. 1's report: one
    line added to the [layouts] table that ends exp. 1's report_with.toml, not added again on a second landing."""
    made, back, repo = tmp_path / "made", tmp_path / "back", tmp_path / "repo"
    back.mkdir()
    _tar(_run_dir(made, "ch6_exp1_pei_positive", complete=True), back / "ch6_exp1_pei_positive_done.tgz")
    with_toml = repo / "results" / "ch6" / "ch6_exp1" / "report_with.toml"
    with_toml.parent.mkdir(parents=True)
    with_toml.write_text('layout = "new defaults"\n[layouts]\n"earlier" = "../variants/learned_biases/ch6_exp1"\n')
    for _ in range(2):
        r = subprocess.run(["bash", str(SCRIPTS / "land_runs.sh"), str(back)], cwd=repo, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert tomllib.loads(with_toml.read_text())["layouts"] == {
        "earlier": "../variants/learned_biases/ch6_exp1", "new defaults, pei_mode positive": "../ch6_exp1_pei_positive"}
    assert (repo / "results" / "ch6" / "ch6_exp1_pei_positive" / "manifest.json").exists()

"""Every committed run directory with compact metrics rebuilds byte for byte with `imjax report`
(from a fresh clone's files: config, manifest, replication table, metrics_compact.npz)."""

import shutil
import subprocess
from pathlib import Path

import pytest

from imjax import config as cfgmod
from imjax.cli import main
from imjax.experiments.runs import REPORT_WITH

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _committed_runs() -> list[Path]:
    """Run directories whose metrics_compact.npz git tracks (not a local run under results/, which git
    ignores, nor a run under results/unfinished/, kept there to be continued or merged, without a report);
    every one found where the tree is no git checkout."""
    found = sorted(p.parent for p in RESULTS.rglob("metrics_compact.npz") if "unfinished" not in p.relative_to(RESULTS).parts)
    try:
        out = subprocess.run(["git", "ls-files", "--", "results"], cwd=RESULTS.parent, capture_output=True,
                             text=True, timeout=30, check=True).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return found
    tracked = {(RESULTS.parent / f).parent for f in out if f.endswith("metrics_compact.npz")}
    return [p for p in found if p in tracked] if out else found


RUNS = _committed_runs()
INPUTS = {"config.toml", "manifest.json", "replications.json", "metrics_compact.npz"}
LOCK = ".imjax.lock"  # the run directory's lock (engine/lock.py), held by `imjax report`: no output
# the scene renders (analysis/ch5_render, which needs OpenGL) that a chapter-5 report embeds but does not make
RENDERS = "figures/scene_*.png"


def _copy_inputs(run_dir: Path, copy: Path, companions: bool = True) -> None:
    """The run's input files, and where it names runs to set beside it (report_with.toml, read as
    experiments/runs.load_companions reads it), that file and those runs' inputs at the same relative places."""
    copy.mkdir(parents=True)
    for name in INPUTS:
        shutil.copy(run_dir / name, copy / name)
    for render in run_dir.glob(RENDERS):
        (copy / render.parent.name).mkdir(exist_ok=True)
        shutil.copy(render, copy / render.parent.name / render.name)
    with_file = run_dir / REPORT_WITH
    if companions and with_file.exists():
        shutil.copy(with_file, copy / REPORT_WITH)
        for table in cfgmod.read_toml(with_file).values():
            for rel in table.values() if isinstance(table, dict) else ():
                _copy_inputs((run_dir / rel).resolve(), (copy / rel).resolve(), companions=False)


@pytest.mark.parametrize("run_dir", RUNS, ids=[str(p.relative_to(RESULTS)) for p in RUNS])
def test_report_rebuilds_the_committed_outputs(run_dir, tmp_path, capsys):
    copy = tmp_path / run_dir.name
    _copy_inputs(run_dir, copy)
    assert main(["report", str(copy)]) == 0, capsys.readouterr().err
    written = sorted(p.relative_to(copy) for p in copy.rglob("*")
                     if p.is_file() and p.name not in INPUTS | {REPORT_WITH, LOCK})
    assert written, "the report wrote nothing"
    for rel in written:
        assert (run_dir / rel).read_bytes() == (copy / rel).read_bytes(), f"{rel} differs from the committed file"


# every committed run carries its compact metrics; a run committed without them (its metrics.npz left on the
# device machine) would be named here until rerun there (scripts/device/full_runs.sh)
WITHOUT_COMPACT_METRICS: set[str] = set()


def test_every_committed_run_has_compact_metrics():
    runs = {str(p.parent.relative_to(RESULTS)) for p in RESULTS.rglob("replications.json")}
    missing = {r for r in runs if not (RESULTS / r / "metrics_compact.npz").exists()}
    assert missing == WITHOUT_COMPACT_METRICS, f"runs without metrics_compact.npz: {sorted(missing)}"


def test_layout_b_is_its_calibrations_choice_and_shares_nothing_with_the_first():
    """results/ch4/ch4_full_layout_b uses the objects its calibration chose (calibration.layout_centres over
    results/ch4_calibration_b/layout.json, the unreachable ones of layout A), differs from ch4_full in
    nothing else, and that calibration tried none of the first calibration's candidates."""
    import json

    from imjax import config as cfgmod
    from imjax.analysis.calibration import layout_centres
    from imjax.experiments import ch4, ch4_calibration, registry

    a = registry.load_config(RESULTS / "ch4" / "ch4_full" / "config.toml")
    b = registry.load_config(RESULTS / "ch4" / "ch4_full_layout_b" / "config.toml")
    layout = json.loads((RESULTS / "ch4_calibration_b" / "layout.json").read_text())
    assert [list(c) for c in b.world.object_centres] == layout_centres(layout, ch4.DEFAULT_CENTRES[4:])
    assert cfgmod.override(b, "world.object_centres", a.world.object_centres) == a
    first = ch4_calibration.candidates(registry.load_config(RESULTS / "ch4_calibration" / "config.toml"))
    second = ch4_calibration.candidates(registry.load_config(RESULTS / "ch4_calibration_b" / "config.toml"))
    assert not set(first) & set(second)


def _layout_centres(calibration: Path) -> tuple:
    import json

    layout = json.loads((calibration / "layout.json").read_text())
    return layout["meets_rule"], tuple((s["x"], s["y"], s["z"]) for s in layout["spheres"])


def test_chapter_5_layouts_b_and_c_are_their_calibrations_choices_and_chapter_6_uses_b():
    """configs/ch5_full_layout_b.toml and icub_reach.CALIBRATED_SPHERE_CENTRES hold the spheres the layout rule
    chose from the calibration on the learned biases (results/ch5/variants/learned_biases/ch5_calibration, which
    meets the rule), configs/ch5_full_layout_c.toml those it chose from the rerun on the new defaults
    (results/ch5_calibration: no set meets the rule there, the closest is used); each layout.json is checked by
    the report rebuild above. Each config differs from the symmetric run's in the spheres alone (layout B's
    committed runs, the learned-bias variant, in the actor bias too); every chapter-6 config uses layout B
    (exp. 3 the first three) with the eye's neck at icub_eye.VISION_NECK_DEG."""
    from imjax.envs import icub_reach
    from imjax.experiments import registry
    from imjax.robots import icub_eye

    meets_b, centres_b = _layout_centres(RESULTS / "ch5" / "variants" / "learned_biases" / "ch5_calibration")
    meets_c, centres_c = _layout_centres(RESULTS / "ch5_calibration")
    assert meets_b and centres_b == icub_reach.CALIBRATED_SPHERE_CENTRES
    assert not meets_c and len(set(centres_c)) == 4
    configs = RESULTS.parent / "configs"
    a = registry.load_config(configs / "ch5_full.toml")
    for name, centres in (("ch5_full_layout_b.toml", centres_b), ("ch5_full_layout_c.toml", centres_c)):
        layout = registry.load_config(configs / name)
        assert layout.world.sphere_centres == centres, name
        assert cfgmod.override(layout, "world.sphere_centres", a.world.sphere_centres) == a, name
    b = registry.load_config(configs / "ch5_full_layout_b.toml")
    for landed in RESULTS.glob("ch5/**/ch5_full_layout_[bc]/config.toml"):  # the full runs on them, as committed
        ran = registry.load_config(landed)
        layout = registry.load_config(configs / f"{landed.parent.name}.toml")
        assert cfgmod.override(layout, "learning.actor_bias", ran.learning.actor_bias) == ran, landed
    for path in sorted(configs.glob("ch6_*.toml")):
        w = registry.load_config(path).world
        assert w.sphere_centres == icub_reach.CALIBRATED_SPHERE_CENTRES[:len(w.sphere_centres)], path.name
        assert {"pitch": w.neck_pitch, "yaw": w.neck_yaw} == icub_eye.VISION_NECK_DEG, path.name
    assert b.world.sphere_centres == icub_reach.CALIBRATED_SPHERE_CENTRES


def test_the_results_front_page_lists_every_committed_run(tmp_path):
    """results/README.md is `imjax report --index results` over the committed runs: one row each, with a link
    to its report; rebuilt here from the committed files it reads, it is the same text."""
    from imjax.analysis import index

    committed = (RESULTS / index.INDEX).read_text()
    for run_dir in RUNS:
        assert f"]({run_dir.relative_to(RESULTS).as_posix()}/report.md)" in committed, run_dir
    copy = tmp_path / "results"
    for run_dir in RUNS:  # the files the index reads
        dest = copy / run_dir.relative_to(RESULTS)
        dest.mkdir(parents=True)
        for name in ("manifest.json", "report.md", "config.toml", "report_with.toml"):
            if (run_dir / name).exists():
                shutil.copy(run_dir / name, dest / name)
    assert main(["report", "--index", str(copy)]) == 0
    assert (copy / index.INDEX).read_text() == committed

"""The chapter-5 calibration (issue 16): the layout rule on hand-made calibration tables, and a smoke run."""

import json
import math

import pytest

from imjax.analysis.ch5_calibration import layout_rule


def _row(candidate, y, z, right, left):
    return {"candidate": candidate, "x": -0.30, "y": y, "z": z, "right_median": right, "left_median": left}


def _table(e_left=1000.0):
    """Right side: A opposite (left) arm 2.5× faster, B same-side arm 3× faster, G opposite-faster but slow
    and 1 cm from A. Left side: D opposite (right) 2× faster, E opposite 1000/600 = 1.67× faster, F same-side
    5× faster."""
    return [_row("A", 0.05, 0.30, 1000.0, 400.0), _row("B", 0.05, 0.12, 500.0, 1500.0),
            _row("G", 0.06, 0.30, 30000.0, 10000.0), _row("D", -0.05, 0.30, 450.0, 900.0),
            _row("E", -0.05, 0.12, 600.0, e_left), _row("F", -0.05, 0.21, 4000.0, 800.0)]


def test_the_layout_rule_picks_the_one_set_that_meets_it():
    layout = layout_rule(_table())
    assert layout["meets_rule"] and layout["penalty"] == 0.0
    assert [s["candidate"] for s in layout["spheres"]] == ["A", "B", "D", "E"]  # right pair, left pair; upper first
    assert [s["wanted"] for s in layout["spheres"]] == ["opposite", "same side", "opposite", "opposite"]
    assert [s["faster_arm"] for s in layout["spheres"]] == ["left", "right", "right", "right"]
    assert [s["faster_arm_trials"] for s in layout["spheres"]] == [400.0, 500.0, 450.0, 600.0]  # spread 1.5 ≤ 3


def test_without_a_set_that_meets_it_the_closest_is_taken_and_said_so():
    layout = layout_rule(_table(e_left=720.0))  # E's opposite arm only 1.2× faster
    assert not layout["meets_rule"]
    assert [s["candidate"] for s in layout["spheres"]] == ["A", "B", "D", "E"]
    assert layout["penalty"] == pytest.approx(math.log(1.5 / 1.2))
    with pytest.raises(ValueError, match="two candidates on each side"):
        layout_rule(_table()[:3])


def test_a_smoke_calibration_runs_and_reports(tmp_path):
    from imjax.cli import main
    from imjax.experiments import registry
    from imjax.experiments.runs import report

    main(["run", "configs/ch5_calibration_smoke.toml", "--out", str(tmp_path / "cal"), "--no-progress"])
    layout = json.loads((tmp_path / "cal" / "layout.json").read_text())
    table = json.loads((tmp_path / "cal" / "replications.json").read_text())
    cfg = registry.load_config("configs/ch5_calibration_smoke.toml")
    assert len(table) == 8 * 2 * cfg.replications and {r["arm"] for r in table} == {"right", "left"}
    assert len(layout["spheres"]) == 4 and (tmp_path / "cal" / "figures" / "calibration.png").exists()
    assert "## The layout" in report(tmp_path / "cal")

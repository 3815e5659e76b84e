"""The chapter-3 report's measures (analysis/ch3_report.py) on small arrays worked by hand: test counts as
fractions, rise-and-fade, the ordering finding per variant, the grasp-lock count, and a sensitivity-map
report with its figures."""

from pathlib import Path

import numpy as np
import pytest

from imjax.analysis import ch3_report as r
from imjax.analysis import ch3_study
from imjax.analysis import study_table as st
from imjax.engine.store import SavedRun
from imjax.experiments import ch3
from imjax.systems import dopamine as d


def test_test_counts_become_the_studys_fractions():
    counts = np.zeros(len(d.TEST_COUNTS), np.int32)
    for name, value in (("eaten", 10), ("look_trials", 25), ("look_steps", 300), ("grasp_steps", 1000), ("steps", 1200)):
        counts[d.TEST_COUNTS.index(name)] = value
    f = d.test_fractions(counts, 50)
    assert f["eaten"] == pytest.approx(0.2) and f["look_trials"] == pytest.approx(0.5)
    assert f["look_steps"] == pytest.approx(0.25) and f["grasp_steps"] == pytest.approx(1000 / 1200)
    assert set(f) == set(d.TEST_MEASURES)


def test_rise_and_fade_by_hand():
    np.testing.assert_allclose(ch3_study.running_mean(np.array([2.0, 4.0, 6.0, 8.0]), 3), [3.0, 4.0, 6.0, 7.0])
    up_down = np.concatenate([np.linspace(0.01, 0.2, 30), np.linspace(0.2, 0.02, 60)])
    out = ch3_study.rise_and_fade(up_down)
    assert out["rose"] and out["faded"] and 25 <= out["peak_block"] <= 35
    # block by block: the peak 0.2 at block 29 (the first of the two), half of it first at block 30 + 33
    # (0.2 - 33 × 0.18 / 59 = 0.0993; 32 steps leave 0.1024)
    raw = ch3_study.rise_and_fade(up_down, 1)
    assert (raw["peak_block"], raw["half_block"], raw["rose"], raw["faded"]) == (29, 63, True, True)
    assert raw["first"] == pytest.approx(0.01) and raw["peak"] == pytest.approx(0.2)
    flat = ch3_study.rise_and_fade(np.full(50, 0.1))
    assert not flat["rose"] and not flat["faded"]
    rising = ch3_study.rise_and_fade(np.linspace(0.01, 0.3, 50))  # never fades
    assert rising["rose"] and not rising["faded"]


def _run(tmp: Path, eaten: dict, variants=("default", "carry=snap"), reps=6, tests=20) -> SavedRun:
    """A synthetic run: per (variant, condition) every replication eats `eaten[...]` of its 50 test trials;
    intrinsic's Rf rises then fades, and one extrinsic replication of each variant grasps at every step."""
    cfg = ch3.Ch3Config(setups=(1,), variants=variants, replications=reps,
                        protocol=ch3.Ch3Protocol(trials=tests * 500, trials_per_segment=500, test_trials=50))
    table = [{"setup": 1, "condition": c, "reward_eat": 15.0, "variant": v, "rep": i}
             for c in d.CONDITIONS for v in variants for i in range(reps)]
    n = len(table)
    counts = np.zeros((n, tests, len(d.TEST_COUNTS)), np.int32)
    counts[..., d.TEST_COUNTS.index("steps")] = 1000
    counts[..., d.TEST_COUNTS.index("grasp_steps")] = 500
    rewards = np.zeros((n, tests, len(d.REWARD_EVENTS)), np.float32)
    bump = np.concatenate([np.linspace(0.01, 0.3, tests // 2), np.linspace(0.3, 0.01, tests - tests // 2)])
    for i, row in enumerate(table):
        counts[i, :, d.TEST_COUNTS.index("eaten")] = round(50 * eaten[(row["variant"], row["condition"])]) + row["rep"] % 2
        if row["condition"] == "intrinsic":
            rewards[i, :, d.REWARD_EVENTS.index("Rf")] = bump
        if row["condition"] == "extrinsic" and row["rep"] == 0:
            counts[i, :, d.TEST_COUNTS.index("grasp_steps")] = 1000
    metrics = {"test_success": counts, "eaten_trials": counts[..., 0] * 10, "steps": np.full((n, tests), 20_000),
               "reward_events_per_step": rewards}
    return SavedRun(tmp, cfg, metrics, table, {"segments_done": tests, "device": {}}, {})


def test_the_ordering_finding_and_the_map_per_variant(tmp_path):
    eaten = {("default", "intrinsic"): 0.8, ("default", "subtasks"): 0.4, ("default", "extrinsic"): 0.0,
             ("carry=snap", "intrinsic"): 0.2, ("carry=snap", "subtasks"): 0.4, ("carry=snap", "extrinsic"): 0.0}
    a = r.analyse(_run(tmp_path, eaten))
    assert a.variants == ["default", "carry=snap"]
    assert float(a.final[(1, "intrinsic", 15.0, "default")]["eaten"][0]) == pytest.approx(0.8)
    rows = {row["key"]: row["ours"] for row in st.compare(r.FINDINGS, {v: r.View(a, v) for v in a.variants})}
    verdict = lambda key, v="default": rows[key][v]["verdict"]  # noqa: E731
    assert verdict("s1_learn") == st.PARTLY  # intrinsic 0.8 learns (≥ 0.5), sub-tasks 0.4 does not
    assert verdict("s1_learn", "carry=snap") == st.NOT_REPRODUCED
    assert verdict("s1_extrinsic") == st.REPRODUCED  # 0 and 1 of 50 < 0.2
    assert verdict("s1_fastest") == st.REPRODUCED and verdict("s1_fastest", "carry=snap") == st.NOT_REPRODUCED
    # groups of 6 fully apart: Kruskal-Wallis H ≈ 12 / (18 · 19) · 6 (3.5² + 9.5² + 15.5²) − 57 = 15.2, p ≈ 5e-4
    # (4.2e-4 with the ties' correction) < 0.001; adjacent Dunn z = 6 / √9.5 = 1.95, p 0.05 × 3 (Bonferroni):
    # sub-tasks vs extrinsic not < 0.001
    assert verdict("s1_tests") == st.PARTLY and "Kruskal-Wallis p 0.00042" in rows["s1_tests"]["default"]["ours"]
    assert verdict("s1_rf") == st.REPRODUCED  # rises 30×, back to 0.01, halved by 8,000 trials
    assert verdict("s1_rt") == st.NOT_REPRODUCED  # Rt is 0 throughout
    assert verdict("s1_subtasks") == st.NOT_REPRODUCED  # the synthetic eye never foveates
    for key in ("s1_sweep_extrinsic", "s1_sweep_pair", "s2_most", "s2_low", "s2_tests", "s2_subtasks_eye",
                "s2_intrinsic_eye", "s2_sweep"):  # set-up 1 at Re 15 only
        assert verdict(key) == st.NOT_MEASURED, key
    m = r.mechanisms(a, (1, "extrinsic", 15.0, "default"))
    assert (m["grasp_never"], m["grasp_always"], m["n"]) == (0, 1, 6) and m["first_eating_trial"] is None
    assert m["eaten_grasp_always"] == 0.0 and m["eaten_grasp_never"] is None  # rep 0 eats 0 + 0 of 50
    mi = r.mechanisms(a, (1, "intrinsic", 15.0, "default"))
    assert mi["first_eating_trial"] == 500
    # Rf block by block: 0.01 → 0.3 over blocks 1-10, down again over 11-20 by 0.29 / 9 a block; the peak's
    # first block is the 10th (5,000 trials) and the first at most 0.15 is the 16th (0.3 - 5 × 0.0322 = 0.139)
    assert mi["rf_block_first"] == pytest.approx(0.01) and mi["rf_block_peak"] == pytest.approx(0.3)
    assert (mi["rf_block_peak_trial"], mi["rf_block_half_trial"]) == (5_000, 8_000)
    text = "\n".join(r.reading(a, st.compare(r.FINDINGS, {v: r.View(a, v) for v in a.variants}),
                                {c: r.mechanisms(a, c) for c in a.cells}, "default"))
    assert "at 1 of 1 Re values" in text  # intrinsic eats most
    assert "a peak of 0.300 at 5,000 trials, and falls to half of it by 8,000 trials" in text
    assert "*set-up 1: intrinsic rises fastest and ends highest*: reproduced by default." in text


def test_a_sensitivity_report_writes_its_map_and_figures(tmp_path):
    eaten = {(v, c): x for v in ("default", "carry=snap") for c, x in zip(d.CONDITIONS, (0.6, 0.0, 0.3))}
    text = r.write_report(_run(tmp_path, eaten))
    assert "## The sensitivity map (§2.5)" in text and "| carry=snap | **partly**" in text
    for name in ("curves", "zoom_intrinsic", "final_eaten", "sensitivity"):
        assert (tmp_path / "figures" / f"{name}.png").exists(), name
    assert (tmp_path / "curves.csv").read_text().count("\n") == 2 * 3 * 20 + 1


def test_the_answers_name_sub_tasks_touch_hold_eat_and_the_grasp_lock(tmp_path):
    """The issue's questions in numbers (ch3_report.answers): set-up 1's sub-tasks touch, hold and eat per Re, and
    the replications whose grasp ends locked (one extrinsic replication grasps at every step)."""
    eaten = {(v, c): x for v in ("default",) for c, x in zip(d.CONDITIONS, (0.6, 0.0, 0.3))}
    a = r.analyse(_run(tmp_path, eaten, variants=("default",)))
    text = "\n".join(r.answers(a, "default"))
    assert "this run: Re 15: touch 0.00, hold 0.00, eat 0.31 (6 of 6 replications eat ≥ 0.05)" in text
    assert "this run: 1 of 18 (0 never-on, 1 always-on)" in text

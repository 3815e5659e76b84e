import numpy as np
import pytest

from imjax.analysis.scores import meets, success_counts, trials_to_criterion, trials_to_threshold
from imjax.analysis.stats import kruskal_dunn


def test_trials_to_criterion_by_hand():
    ts = np.zeros((2, 4, 8), np.float32)
    ts[0, 2, :4] = 0.95  # replication 0 reaches at the 3rd test
    ts[0, 3, :4] = 1.0
    ts[1, :, :4] = 0.5  # replication 1 never
    ts[1, :, 4:] = 1.0  # impossible tasks do not count
    score, final, reached = trials_to_criterion(ts, (0, 1, 2, 3), 500, 2000, 20)
    assert score.tolist() == [1500, 2000] and reached.tolist() == [True, False]
    np.testing.assert_allclose(final, [1.0, 0.5])
    ts[1, 3, :4] = 1.0  # met first at the last test: scored as the cap, but reached
    score, final, reached = trials_to_criterion(ts, (0, 1, 2, 3), 500, 2000, 20)
    assert score.tolist() == [1500, 2000] and reached.tolist() == [True, True]


def test_counts_that_average_to_95_percent_reach_it_in_float32():
    """46, 50, 49 and 45 successes of 50 are 190 of 200, exactly 95%; their float32 mean is 0.9499999."""
    ts = (np.array([46, 50, 49, 45], np.float32) * np.float32(1 / 50))[None, None, :]  # as jnp.mean makes them
    assert ts.mean(axis=2)[0, 0] < np.float32(0.95)  # the float mean misses it
    score, final, reached = trials_to_criterion(ts, range(4), 500, 500, 50)
    assert reached.tolist() == [True] and score.tolist() == [500] and final[0] == 0.95
    just_under = (np.array([46, 50, 49, 44], np.float32) / 50)[None, None, :]
    assert trials_to_criterion(just_under, range(4), 500, 500, 50).reached.tolist() == [False]
    assert meets(19, 20).item() and not meets(18, 20).item()


def test_success_counts_refuses_rates_that_are_no_counts():
    assert success_counts(np.float32([0.02, 0.98]), 50).tolist() == [1, 49]
    with pytest.raises(ValueError, match="not counts"):
        success_counts(np.float32([0.013]), 50)
    with pytest.raises(ValueError, match="not counts"):
        success_counts(np.float32([np.nan]), 50)


def test_calibration_trials_to_threshold():
    s = np.array([[50, 96, 99], [10, 20, 30], [94, 95, 0]])
    assert trials_to_threshold(s, 100, 0.95, 999).tolist() == [200, 999, 200]
    assert trials_to_threshold(np.array([[19]]), 20, 0.95, 999).tolist() == [20]  # 19/20 is 95%


def test_kruskal_dunn_detects_a_shift_and_not_noise():
    rng = np.random.default_rng(0)
    same = kruskal_dunn({"a": rng.normal(size=30), "b": rng.normal(size=30)})
    assert same["kruskal"]["p"] > 0.01
    shifted = kruskal_dunn({"a": rng.normal(size=30), "b": rng.normal(size=30), "c": rng.normal(size=30) + 3})
    assert shifted["kruskal"]["p"] < 1e-6 and shifted["kruskal"]["df"] == 2
    d = shifted["dunn_bonferroni"]
    assert d["a"]["c"] < 1e-4 and d["b"]["c"] < 1e-4 and d["a"]["b"] > 0.05
    assert d["a"]["c"] == pytest.approx(d["c"]["a"])
    assert kruskal_dunn({"a": np.ones(3)})["kruskal"] is None


def test_run_info_texts():
    from imjax.analysis.run_info import device_text, wall_time_text

    m = {"device": {"count": 1, "kinds": ["NVIDIA H100 80GB HBM3"], "platform": "gpu"}, "calls": [220.6, 347.5],
         "wall_seconds_total": 568.1, "compile_seconds": 20.0}
    assert device_text(m) == "1 × NVIDIA H100 80GB HBM3 (gpu)"
    assert wall_time_text(m) == "Wall time: 568.1 s over 2 calls (220.6 + 347.5 s); compile 20.0 s (last call)."
    assert wall_time_text({"wall_seconds_this_call": 3.0}) == "Wall time: 3.0 s; compile 0.0 s (last call)."
    h200, cpu = "1 × NVIDIA H200 (gpu)", "1 × cpu (cpu)"
    mixed = {**m, "call_devices": [h200, h200, cpu, None], "call_segments": [10, 24, 60, 100]}
    assert device_text(mixed) == (f"{h200} for segments 1-24, {cpu} for segments 25-60, an unrecorded device "
                                  "for segments 61-100")
    h100 = "1 × NVIDIA H100 80GB HBM3 (gpu)"
    assert device_text({**m, "call_devices": [h100, h100], "call_segments": [1, 2]}) == h100
    # a merged run (experiments/runs.merge_runs): each part's device, wall time and commit, with what it holds
    from imjax.analysis.run_info import git_commit_text

    merged = {"parts": [{**mixed, "git_commit": "abc", "merged_values": ["GRAIL", "DS"]},
                        {"device": {"count": 1, "kinds": ["cpu"], "platform": "cpu"}, "calls": [10.0, 5.5],
                         "git_commit": "def", "merged_values": ["GRAIL4G"]}]}
    assert device_text(merged) == (f"{h200} for segments 1-24, {cpu} for segments 25-60, an unrecorded device for "
                                   f"segments 61-100 (GRAIL, DS); {cpu} (GRAIL4G)")
    assert wall_time_text(merged) == "Wall time: 583.6 s in 2 merged runs (568.1 s (GRAIL, DS) + 15.5 s (GRAIL4G))."
    assert git_commit_text(merged) == "Git commits abc (GRAIL, DS); def (GRAIL4G)."
    assert git_commit_text(m | {"git_commit": "abc"}) == "Git commit abc."


def test_ch6_report_texts():
    from imjax.analysis.ch6_report import formed_text, p_text

    assert p_text(0.0) == p_text(9e-13) == "< 1e-12" and p_text(1.14e-12) == "1.14e-12" and p_text(0.0458) == "0.0458"
    assert formed_text({"formed_goals_at_end": 1.4}) == "1.4"
    assert formed_text({"formed_goals_at_end": float("nan")}) == formed_text({}) == "—"  # DS, CS: given goals


def _ch5_known_run(run_dir, sphere_centres=None):
    """A chapter-5 SavedRun with known metrics: 3 DS + 3 CS replications, the DS on expert 7 (left arm)
    for every goal; mean success reaches 1 at test 1, 1, 2 (DS) and 3, 3, never (CS)."""
    from imjax.engine.store import SavedRun
    from imjax.experiments import ch5

    world = ch5.Ch5World(sphere_centres=sphere_centres) if sphere_centres else ch5.Ch5World()
    cfg = ch5.Ch5Config(replications=3, world=world, protocol=ch5.Ch5Protocol(trials=40, trials_per_segment=10,
                                                                              test_trials_per_goal=2, max_steps=20))
    table = [{"system": s, "rep": r} for s in ("DS", "CS") for r in range(3)]
    ts = np.zeros((6, 4, 4))
    for i, first in enumerate([1, 1, 2, 3, 3, 9]):  # test index at which mean success reaches 1 (9: never)
        ts[i, first:] = 1.0
    expert_q = np.zeros((6, 4, 4, 8))
    expert_q[:3, -1, :, 6] = 1.0  # DS: expert 7 (left arm) for every goal
    steps = np.full((6, 4, 10), 5)
    metrics = {"test_success": ts, "expert_q": expert_q, "trial_steps": steps,
               "trial_goal": np.zeros((6, 4, 10), int), "trial_expert": np.full((6, 4, 10), 6)}
    manifest = {"device": {"count": 1, "kinds": ["cpu"], "platform": "cpu"}, "calls": [1.0, 2.0], "wall_seconds_total": 3.0}
    return SavedRun(run_dir, cfg, metrics, table, manifest)


def test_ch5_report_from_known_metrics(tmp_path):
    """Scores, Kruskal-Wallis, the arm table and its per-goal counts, figures embedded in report.md."""
    from imjax.analysis.ch5_report import write_report

    text = write_report(_ch5_known_run(tmp_path))
    # scores (first test index + 1) × 10: DS 20, 20, 30; CS 40, 40 (met at the last test) and 40 (never; cap 40)
    assert "| DS | 3 | 23 | 20 | 100% | 1.00 | 5.0 |" in text and "| CS | 3 | 40 | 40 | 67% | 0.67 | 5.0 |" in text
    assert "over 2 calls (1.0 + 2.0 s)" in text and "Kruskal-Wallis DS vs CS: H = " in text
    assert "| DS | 0 | left | left | left | left |" in text and "| CS | 2 | right | right | left | left |" in text
    assert "DS goal 1 0/3, goal 2 0/3, goal 3 0/3, goal 4 0/3; CS goal 1 3/0, goal 2 3/0, goal 3 0/3, goal 4 0/3." in text
    for name in ("test_success.png", "score_boxplot.png", "expert_selection_goal1.png", "steps_per_trial.png",
                 "arm_per_sphere.png"):
        assert (tmp_path / "figures" / name).exists() and f"![{name}](figures/{name})" in text
    assert "scene_eye" not in text  # renders are listed only where they were made
    assert "side by side" not in text and not (tmp_path / "figures" / "layouts_arm_per_sphere.png").exists()


def test_ch5_report_sets_a_second_layout_beside_the_first(tmp_path):
    """With layout B named in report_with.toml: one table row per layout and system (its spheres, scores,
    Kruskal-Wallis, the spheres the system reaches mostly with the opposite arm) and the three layout figures."""
    from imjax.analysis.ch5_report import write_report
    from imjax.envs import icub_reach

    b = _ch5_known_run(tmp_path / "b", icub_reach.CALIBRATED_SPHERE_CENTRES)
    text = write_report(_ch5_known_run(tmp_path / "a")._replace(companions={"layout": "A", "layouts": {"B": b}}))
    # the DS reaches every sphere with the left arm: on either layout, the right-side goals 1 and 2 are opposite
    assert "| A | (-0.27, 0.05, 0.3), (-0.3, 0.05, 0.12), (-0.27, -0.05, 0.3), (-0.3, -0.05, 0.12) | DS | 3 | 23 | 20 " \
           "| 100% | 1.00 | H = " in text
    assert "| B | (-0.36, 0.05, 0.28), (-0.36, 0.1, 0.1), (-0.3, -0.1, 0.22), (-0.36, -0.1, 0.1) | DS |" in text
    assert text.count("| 2 of 4 (goals 1, 2) |") == 2 and text.count("| CS | 3 | 40 | 40 | 67% | 0.67 |  | 0 of 4 |") == 2
    for name in ("layouts_score_boxplot.png", "layouts_arm_per_sphere.png", "layouts_test_success.png"):
        assert (tmp_path / "a" / "figures" / name).exists() and f"![{name}](figures/{name})" in text


def test_paired_rise_by_hand():
    """Two of three replications rose (one stayed): W+ = 1 + 2 = 3, exact one-sided p = P(W+ >= 3) = 1/4."""
    from imjax.analysis.stats import paired_rise

    r = paired_rise(np.array([0.0, 0.0, 0.1]), np.array([0.5, 0.4, 0.1]))
    assert (r["n"], r["rose"], r["fell"]) == (3, 2, 0)
    assert r["mean_before"] == pytest.approx(0.1 / 3) and r["mean_after"] == pytest.approx(1.0 / 3)
    assert r["wilcoxon"]["statistic"] == 3.0 and r["wilcoxon"]["p"] == pytest.approx(0.25)
    assert paired_rise(np.ones(3), np.ones(3))["wilcoxon"] is None


def _hand_table():
    """A small chapter-4 score table: PE-TP and PEI-TP at 2 learning rates × 4 replications, PE-SP at 2, and
    RND (no η) with 4 replications; PE-TP's best η is 1 on replications 0-1 but 0 on 2-3."""
    scores = {("PE-TP", 0): [900, 800, 100, 200], ("PE-TP", 1): [300, 400, 700, 800],
              ("PE-SP", 0): [500, 600, 650, 550], ("PE-SP", 1): [1000, 1000, 950, 990],
              ("PEI-TP", 0): [150, 250, 350, 450], ("PEI-TP", 1): [600, 700, 800, 900],
              ("RND", -1): [990, 1000, 980, 1000]}
    return [{"condition": c, "lr_index": i, "rep": rep, "score": s, "final_success": 0.9}
            for (c, i), values in scores.items() for rep, s in enumerate(values)]


def test_the_studys_pooled_family_tests_equal_scipy_and_scikit_posthocs():
    import scikit_posthocs
    from scipy import stats

    from imjax.analysis.ch4_scores import family_tests, pooled_scores

    rows = _hand_table()
    pooled = pooled_scores(rows, ["PE-TP", "PE-SP", "PEI-TP", "RND"])
    assert pooled["PE-TP"].tolist() == [900, 800, 100, 200, 300, 400, 700, 800] and len(pooled["RND"]) == 4
    tests = family_tests(pooled)
    assert set(tests) == {"PE", "PEI"} and tests["PE"]["groups"] == ["PE-TP", "PE-SP", "RND"]
    assert tests["PEI"]["groups"] == ["PEI-TP", "RND"]  # each family with the references TD and RND
    for family, members in (("PE", ["PE-TP", "PE-SP", "RND"]), ("PEI", ["PEI-TP", "RND"])):
        h, p = stats.kruskal(*[pooled[c] for c in members])
        assert tests[family]["kruskal"]["H"] == pytest.approx(h) and tests[family]["kruskal"]["p"] == pytest.approx(p)
        dunn = np.asarray(scikit_posthocs.posthoc_dunn([pooled[c] for c in members], p_adjust="bonferroni"), float)
        for i, a in enumerate(members):
            for j, b in enumerate(members):
                assert tests[family]["dunn_bonferroni"][a][b] == pytest.approx(dunn[i, j])


def test_held_out_best_lr_is_chosen_on_the_first_replications_and_scored_on_the_others():
    from imjax.analysis.ch4_scores import best_lrs, held_out_best_lrs

    rows = _hand_table()
    conditions = ["PE-TP", "PE-SP", "PEI-TP", "RND"]
    # on all four replications PE-TP's η 0 (mean 500) beats η 1 (mean 550)
    assert best_lrs(rows, conditions)["PE-TP"] == 0
    chosen, held_out = held_out_best_lrs(rows, conditions, n_choose=2)
    scores = {c: np.array([r["score"] for r in rs]) for c, rs in held_out.items()}
    assert chosen == {"PE-TP": 1, "PE-SP": 0, "PEI-TP": 0, "RND": -1}  # PE-TP: 350 (η 1) < 850 (η 0) on reps 0-1
    assert scores["PE-TP"].tolist() == [700, 800]  # η 1 on replications 2-3
    assert scores["PEI-TP"].tolist() == [350, 450]
    assert scores["RND"].tolist() == [990, 1000, 980, 1000]  # no η to choose: every replication
    # one replication per η (a quick look at a config): nothing is held out, and no error
    assert held_out_best_lrs([r for r in rows if r["rep"] == 0], conditions, n_choose=0) == ({}, {c: [] for c in conditions})


def test_censored_scores_are_drawn_as_censored():
    """Issue 44: a bar whose mean holds scores of replications that never reached 95% is hatched (with its
    legend entry), and a box plot's point of such a replication is hollow; measured ones stay plain."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from imjax.analysis.score_plots import CENSORED_HATCH, CENSORED_POINT, score_bars, score_boxplot

    fig, (ax, box) = plt.subplots(1, 2)
    summary = {"A": {"mean_score": 100.0, "sd_score": 5.0, "reached_fraction": 1.0, "mean_final_success": 1.0},
               "B": {"mean_score": 350.0, "sd_score": 60.0, "reached_fraction": 0.5, "mean_final_success": 0.8}}
    score_bars(ax, ["A", "B"], summary, cap=400)
    bars = [p for p in ax.patches if np.isfinite(p.get_height())]
    assert [b.get_hatch() for b in bars] == [None, CENSORED_HATCH]
    assert ax.get_ylim()[1] > 400 * 1.3  # room for the legend above the cap
    score_boxplot(box, ["A", "B"], [np.array([90, 110]), np.array([300, 400])], 400,
                  [np.array([True, True]), np.array([True, False])])
    hollow = [c for c in box.collections if len(c.get_offsets()) and c.get_facecolors().size == 0]
    assert [list(c.get_offsets()[:, 1]) for c in hollow] == [[400]]  # B's replication that never reached
    assert CENSORED_POINT in [t.get_text() for t in box.get_legend().get_texts()]
    plt.close(fig)

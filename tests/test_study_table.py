"""The study-vs-imjax tables (issue 15): verdict rules, findings measured on hand-made runs whose scores are
known, and the runs a report sets beside its own (report_with.toml: other layouts, the PEI modes)."""

import json
from pathlib import Path

import numpy as np
import pytest

from imjax.analysis.study_table import NOT_MEASURED, NOT_REPRODUCED, PARTLY, REPRODUCED, holds_on, verdict_of
from imjax.config import ConfigError, dumps_toml, to_dict
from imjax.engine import io
from imjax.experiments import ch4

LEARNABLE = [0, 1, 2, 3]
NEVER = None
# condition -> per learning rate, each replication's first test (index) at which all learnable tasks are
# solved (score = (index + 1) × 10 trials), or NEVER (then final success = FINAL[condition]); cap 100
FIRST_TEST = {
    "PE-TP": [[0, 1, 1, 2], [1, 2, 2, 3]],
    "PE-SAP-TD": [[4, 5, 5, 6], [5, 6, 6, 7]],
    "PE-SP-TD": [[3, 3, 4, 4], [8, 8, 9, NEVER]],
    "PE-SAP": [[NEVER] * 4, [NEVER] * 4],
    "PE-SP": [[NEVER] * 4, [NEVER, NEVER, 9, NEVER]],
    "PE-KB": [[NEVER] * 4, [NEVER] * 4],
    "RND": [[NEVER] * 8],
}
FINAL = {"PE-KB": 0.8, "RND": 0.9, "PE-SAP": 0.5, "PE-SP": 0.5, "PE-SP-TD": 0.9}


def _ch4_run(run_dir: Path, first_test=FIRST_TEST, centres=ch4.DEFAULT_CENTRES) -> Path:
    """A chapter-4 run directory with hand-made metrics: 10 tests of 10 trials, 2 η × 4 replications (RND 8).
    Selections: PE-TP on the easy tasks for 3 tests, then on the difficult ones for 3, then on all 8; the
    others on all 8 evenly."""
    cfg = ch4.Ch4Config(conditions=tuple(first_test), replications=4, replications_no_predictor=8,
                        protocol=ch4.ProtocolConfig(trials=100, trials_per_segment=10, test_trials_per_task=10),
                        world=ch4.WorldConfig(object_centres=centres),
                        predictor=ch4.PredictorConfig(lrs=(0.05, 0.2)))
    table, ts, sel = [], [], []
    for c, per_lr in first_test.items():
        for i, firsts in enumerate(per_lr):
            lr_index = -1 if c == "RND" else i
            for rep, first in enumerate(firsts):
                table.append({"condition": c, "lr": float("nan") if lr_index < 0 else cfg.predictor.lrs[i],
                              "lr_index": lr_index, "rep": rep})
                s = np.zeros((10, 8), np.float32)
                s[:, LEARNABLE] = FINAL.get(c.split(":")[0], 0.5) if first is NEVER else 0.0
                if first is not NEVER:
                    s[first:, LEARNABLE] = 1.0
                ts.append(s)
                k = np.full((10, 8), 5, np.int32)
                if c == "PE-TP":
                    k[:3] = [20, 20, 0, 0, 0, 0, 0, 0]
                    k[3:6] = [0, 0, 20, 20, 0, 0, 0, 0]
                sel.append(k)
    n = len(table)
    metrics = {"test_success": np.stack(ts), "train_selections": np.stack(sel),
               "signal_mean": np.zeros((n, 10, 8), np.float32)}
    run_dir.mkdir(parents=True)
    io.write_text(run_dir / "config.toml", dumps_toml(to_dict(cfg)))
    io.write_json(run_dir / "replications.json", table)
    io.write_json(run_dir / "manifest.json", {"experiment": "ch4", "segments_done": 10, "n_segments": 10,
                                              "complete": True, "device": {"count": 1, "kinds": ["cpu"], "platform": "cpu"}})
    io.write_npz(run_dir / "metrics.npz", metrics)
    return run_dir


def _rows(run_dir: Path) -> dict:
    stats = json.loads((run_dir / "stats.json").read_text())
    return {r["key"]: r for r in stats["study_vs_imjax"]}


def test_verdicts_and_the_layouts_a_finding_holds_on():
    assert verdict_of([True, True]) == REPRODUCED and verdict_of([False, True]) == PARTLY
    assert verdict_of([False]) == NOT_REPRODUCED and verdict_of([]) == NOT_MEASURED
    assert holds_on({"A": REPRODUCED, "B": REPRODUCED}) == "every layout"
    assert holds_on({"A": REPRODUCED, "B": NOT_REPRODUCED}) == "A only"
    assert holds_on({"A": PARTLY, "B": NOT_REPRODUCED}) == "partly on A"
    assert holds_on({"A": REPRODUCED, "B": PARTLY}) == "A; partly on B"
    assert holds_on({"A": NOT_REPRODUCED, "B": NOT_REPRODUCED}) == "none"
    assert holds_on({"A": NOT_MEASURED}) == "-" and holds_on({"this run": REPRODUCED}) == "this layout"
    assert holds_on({"A": NOT_MEASURED, "B": REPRODUCED}) == "B only"  # the one column measured, named


def test_chapter_4_findings_on_a_hand_made_run(tmp_path):
    from scipy import stats

    from imjax.experiments.runs import report

    text = report(_ch4_run(tmp_path / "run"))
    rows = _rows(tmp_path / "run")
    ours = {k: r["ours"]["this run"] for k, r in rows.items()}
    verdict = {k: v["verdict"] for k, v in ours.items()}
    assert text.index("## The study vs imjax") < text.index("## Scores at the best learning rate")
    assert verdict["pe_tp_best"] == REPRODUCED and "PE-TP ranks 1 of 6" in ours["pe_tp_best"]["ours"]
    assert "best replication 10" in ours["pe_tp_best"]["ours"]
    assert verdict["pe_tp_every_replication"] == REPRODUCED and "8 of 8 PE-TP" in ours["pe_tp_every_replication"]["ours"]
    # PE-SP reaches in 1 of 4 replications at its better η: still "never" (under half)
    assert verdict["pe_sap_sp_never"] == REPRODUCED
    assert "PE-SP: at its best η (0.2) 25% of 4 reach, mean curve never" in ours["pe_sap_sp_never"]["ours"]
    assert verdict["pe_td_reach_slower"] == REPRODUCED  # TP's 10-40 vs SAP-TD's 50-80 and SP-TD's: separated
    # per-η means: SP-TD 45 and 95 (range 50), SAP-TD 60 and 70 (range 10)
    assert verdict["pe_sp_td_sensitive"] == REPRODUCED and "PE-SP-TD 50, PE-SAP-TD 10" in ours["pe_sp_td_sensitive"]["ours"]
    assert verdict["pe_kb_rnd"] == REPRODUCED and "PE-KB 80.0%" in ours["pe_kb_rnd"]["ours"]
    # Kruskal-Wallis over the three pooled groups, as scipy computes it; with 8 each p is not < 1e-5
    pooled = {c: [(f + 1) * 10 if f is not NEVER else 100 for per in FIRST_TEST[c] for f in per]
              for c in ("PE-TP", "PE-SAP-TD", "PE-SP-TD")}
    h, p = stats.kruskal(*pooled.values())
    assert f"H = {h:.1f}, p = {p:.2g}" in ours["pe_kw"]["ours"] and verdict["pe_kw"] == PARTLY
    assert verdict["selection_tp"] == REPRODUCED and "peaks at 10 trials" in ours["selection_tp"]["ours"]
    assert verdict["selection_kb"] == REPRODUCED and "task shares 12.5%-12.5%, entropy 1.00" in ours["selection_kb"]["ours"]
    for key in ("pei_tp_best", "pei_cb_reach", "pei_sap_sp_improve", "pei_kb_worst", "pei_kw_kb", "td_like_cb_pei"):
        assert verdict[key] == NOT_MEASURED, key  # no PEI condition, no TD in this run


def test_a_finding_that_fails_is_not_reproduced(tmp_path):
    from imjax.experiments.runs import report

    swapped = {**FIRST_TEST, "PE-TP": FIRST_TEST["PE-SP"], "PE-SP": FIRST_TEST["PE-TP"]}
    report(_ch4_run(tmp_path / "run", swapped))
    verdict = {k: r["ours"]["this run"]["verdict"] for k, r in _rows(tmp_path / "run").items()}
    assert verdict["pe_tp_best"] == NOT_REPRODUCED  # PE-TP ranks 4 of 6 (after SP, SAP-TD, SP-TD)
    assert verdict["pe_tp_every_replication"] == NOT_REPRODUCED  # 1 of 8
    assert verdict["pe_sap_sp_never"] == PARTLY  # PE-SAP never reaches, PE-SP does
    assert verdict["pe_td_reach_slower"] == NOT_REPRODUCED  # both reach, both faster than PE-TP


FAST, SLOW, NEAR_SLOW = [[0, 0, 1, 1], [0, 1, 1, 0]], [[6, 7, 7, 8], [7, 8, 6, 7]], [[6, 7, 7, 8], [7, 8, 6, 6]]


def _pei_verdicts(tmp_path, name, first_test, monkeypatch=None) -> dict:
    from imjax.experiments.runs import report

    report(_ch4_run(tmp_path / name, first_test))
    return {k: r["ours"]["this run"] for k, r in _rows(tmp_path / name).items()}


def test_ch4_verdicts_check_the_direction_significance_and_equivalence(tmp_path, monkeypatch):
    """Issue 41's rules: an ordering counts only where it holds significantly in the study's direction
    (a non-significant or reversed one is no partial credit); TP-PEI must differ by being faster (the
    study's best PEI signal); "TD like the competence-based PEI signals" is no significant difference;
    KB's "almost uniform" holds for both KB conditions; "reaches 95%" is checked both ways."""
    from imjax.analysis import ch4_study

    for name in ("STRONG", "MODERATE"):  # 8 replications cannot give the study's p < 1e-5: any p
        monkeypatch.setattr(ch4_study, name, 1.0)
    cb = {f"PEI-{p}": FAST for p in ("SAP", "SP", "SAP-TD", "SP-TD")}
    base = {"PEI-KB": [[NEVER] * 4] * 2, "RND": [[NEVER] * 8], "PE-KB": [[NEVER] * 4] * 2}
    slow_tp = _pei_verdicts(tmp_path, "slow_tp", {"PEI-TP": SLOW, **cb, **base, "TD": [FAST[0] + FAST[1]],
                                                  "PE-TP": FAST, "PE-SAP-TD": FAST, "PE-SP-TD": FAST})
    assert slow_tp["pei_tp_vs_others"]["verdict"] == PARTLY and "(slower)" in slow_tp["pei_tp_vs_others"]["ours"]
    assert slow_tp["pei_slower"]["verdict"] == PARTLY  # TP slower with PEI (significant); SAP-TD, SP-TD equal
    # like the 4 fast ones; from the slow PEI-TP too, 8 against 8 do not differ after Bonferroni over 28 pairs
    assert slow_tp["td_like_cb_pei"]["verdict"] == REPRODUCED and "Dunn TD vs" in slow_tp["td_like_cb_pei"]["ours"]
    assert slow_tp["pei_kb_worst"]["verdict"] == REPRODUCED and "(1.00×" in slow_tp["pei_kb_worst"]["ours"]
    assert slow_tp["selection_kb"]["verdict"] == REPRODUCED and "PEI-KB" in slow_tp["selection_kb"]["ours"]
    assert slow_tp["pei_cb_reach"]["verdict"] == REPRODUCED and "mean curve at 20" in slow_tp["pei_cb_reach"]["ours"]
    fast_tp = _pei_verdicts(tmp_path, "fast_tp", {"PEI-TP": FAST, **{c: SLOW for c in cb}, **base,
                                                  "TD": [[NEVER] * 8], "PE-TP": SLOW, "PE-SAP-TD": NEAR_SLOW,
                                                  "PE-SP-TD": SLOW})
    assert fast_tp["pei_tp_vs_others"]["verdict"] == REPRODUCED and "(faster)" in fast_tp["pei_tp_vs_others"]["ours"]
    # TP reversed; SAP-TD in the study's order but not significantly; SP-TD equal: nothing counts
    assert fast_tp["pei_slower"]["verdict"] == NOT_REPRODUCED
    # TD never reaches: unlike the fast PEI-TP (p < 1e-5); from the slow ones 8 against 8 do not separate
    assert fast_tp["td_like_cb_pei"]["verdict"] == PARTLY and "TP 2.4e-06" in fast_tp["td_like_cb_pei"]["ours"]


def test_other_layouts_and_the_pei_modes_come_from_report_with_toml(tmp_path):
    from scipy import stats

    from imjax.experiments.runs import report

    main = _ch4_run(tmp_path / "a")
    other = list(ch4.DEFAULT_CENTRES)
    other[0] = (6.5, 3.5)
    _ch4_run(tmp_path / "b", {**FIRST_TEST, "PE-TP": FIRST_TEST["PE-SP"], "PE-SP": FIRST_TEST["PE-TP"]},
             centres=tuple(other))
    modes = {"PEI-TP:abs": [[0, 1, 1, 2], [1, 1, 2, 2]], "PEI-TP:signed": [[6, 7, 7, NEVER], [8, 8, NEVER, NEVER]],
             "RND": [[NEVER] * 8]}
    _ch4_run(tmp_path / "modes", modes)
    (main / "report_with.toml").write_text('layout = "A"\n[layouts]\nB = "../b"\n[pei_modes]\nrun = "../modes"\n')
    text = report(main)
    assert "| # | finding | study | imjax, layout A | verdict A | imjax, layout B | verdict B | holds on |" in text
    row = _rows(main)["pe_tp_best"]
    verdicts = (row["ours"]["A"]["verdict"], row["ours"]["B"]["verdict"], row["holds_on"])
    assert verdicts == (REPRODUCED, NOT_REPRODUCED, "A only")
    assert "its config differs from this run's in `world.object_centres`;" in text
    # the PEI-mode section: each mode's pooled scores, Kruskal-Wallis over the modes as scipy computes it
    abs_scores = [(f + 1) * 10 for per in modes["PEI-TP:abs"] for f in per]
    signed = [100 if f is NEVER else (f + 1) * 10 for per in modes["PEI-TP:signed"] for f in per]
    h, p = stats.kruskal(abs_scores, signed)
    assert "## The PEI modes" in text and f"Kruskal-Wallis over the modes H = {h:.1f}, p = {p:.2g}" in text
    assert f"| PEI-TP | abs | 8 | {np.mean(abs_scores):,.0f} |" in text and (main / "figures" / "pei_modes.png").exists()
    assert json.loads((main / "stats.json").read_text())["pei_modes"]["PEI-TP"]["summary"]["PEI-TP:signed"]["n"] == 8

    (main / "report_with.toml").write_text('[layouts]\nB = "../nowhere"\n')
    with pytest.raises(ConfigError, match=r"report_with.toml: layouts.B = '../nowhere': no run directory"):
        report(main)


def test_chapter_5_findings_on_a_hand_made_run(tmp_path):
    """DS: every goal with a left-arm expert (opposite for the two right-side spheres, goals 1-2), scores 20,
    20, 30; CS: 40, 40, 40. Goal 1's expert: right-arm expert 2 in the first selections, then left-arm 7."""
    from scipy import stats

    from imjax.analysis.ch5_report import write_report
    from imjax.engine.store import SavedRun
    from imjax.experiments import ch5

    cfg = ch5.Ch5Config(replications=3, protocol=ch5.Ch5Protocol(trials=40, trials_per_segment=10,
                                                                 test_trials_per_goal=2, max_steps=20))
    table = [{"system": s, "rep": r} for s in ("DS", "CS") for r in range(3)]
    ts = np.zeros((6, 4, 4))
    for i, first in enumerate([1, 1, 2, 3, 3, 3]):
        ts[i, first:] = 1.0
    expert_q = np.zeros((6, 4, 4, 8))
    expert_q[:3, -1, :, 6] = 1.0
    trial_expert = np.full((6, 4, 10), 6)
    trial_expert[:, 0, :5] = 1  # goal 1's first five selections: a right-arm expert
    metrics = {"test_success": ts, "expert_q": expert_q, "trial_steps": np.full((6, 4, 10), 5),
               "trial_goal": np.zeros((6, 4, 10), int), "trial_expert": trial_expert}
    text = write_report(SavedRun(tmp_path, cfg, metrics, table, {"calls": [1.0]}))
    rows = {r["key"]: r["ours"]["this run"] for r in json.loads((tmp_path / "stats.json").read_text())["study_vs_imjax"]}
    assert text.index("## The study vs imjax") < text.index("## Scores")
    assert rows["both_full"]["verdict"] == REPRODUCED and "DS 100.0% (n = 3), CS 100.0% (n = 3)" in rows["both_full"]["ours"]
    h, p = stats.kruskal([20, 20, 30], [40, 40, 40])
    assert "DS 23 vs CS 40" in rows["ds_faster"]["ours"] and f"p = {p:.2g}" in rows["ds_faster"]["ours"]
    assert p < 0.05 and rows["ds_faster"]["verdict"] == PARTLY  # faster, p = 0.034: significant, not < 1e-4
    assert rows["opposite_arm"]["verdict"] == PARTLY and rows["opposite_arm"]["ours"].startswith("2 of 4 spheres")
    # each goal's score is the mean's; Mann-Whitney 3 vs 3 gives p = 0.059: the CS is significantly slower on
    # no goal, which holds for the two same-side goals (3, 4) and fails for the two opposite ones
    assert stats.mannwhitneyu([20, 20, 30], [40, 40, 40]).pvalue > 0.05
    assert rows["cs_slower_opposite"]["verdict"] == PARTLY
    assert rows["goal1_history"]["verdict"] == REPRODUCED
    assert "3 of 3 DS replications try experts of both arms" in rows["goal1_history"]["ours"]
    assert "3 of 3 settle on one expert (≥ 80% of the last 100), 3 on a left-arm one" in rows["goal1_history"]["ours"]

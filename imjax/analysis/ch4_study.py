"""The study's chapter-4 findings (docs/study_results.md), each measured on a chapter-4 analysis.

Measured as the study measures them: each condition's replications at every learning rate pooled
(ch4_scores.pooled_scores, 9 η × n; TD and RND their own), tested within a family. "Reaches 95%" is
stated both ways and both are checked: at least half of those replications reach it (the median
under the cap), and their mean test-success curve reaches it (the study's figures show means; in
integer counts, scores.meets). Absolute trial counts depend on the layout (the study gives none); the
verdicts are on orderings, reaching and tests, our absolute values beside. An ordering counts only
where it holds in the study's direction and is significant; a "like" is an equivalence rule (no
significant difference). The rules are fixed here and in docs/decisions.md ("Chapter-4 verdict rules")
before any run they judge; thresholds not in the study are [D].
"""

from __future__ import annotations

import numpy as np

from imjax.analysis.ch4_scores import family_of, lr_label, pooled_scores, selection_fractions
from imjax.analysis.scores import meets, success_counts
from imjax.analysis.stats import kruskal_dunn, mann_whitney
from imjax.analysis.study_table import NOT_MEASURED, Finding, Measured, not_measured, verdict_of

# The chapter-4 layout convention (models.md §3.1): tasks 0-1 easy, 2-3 difficult, 4-7 out of reach.
EASY_TASKS, DIFFICULT_TASKS = (0, 1), (2, 3)
STUDY_TRIALS, STUDY_REPLICATIONS = 400_000, 2_520  # the study's scale (models.md §6): trials each, replications
STUDY_CONFIG = "configs/ch4_full.toml"  # the config of that scale
COMPETENCE_PREDICTORS = ("SAP", "SP", "SAP-TD", "SP-TD", "TP")  # every predictor but KB
UNIFORM_FACTOR = 2.0  # [D] "almost uniform": every task's share of the selections within a factor 2 of 1/8
BEST_REPLICATION_FACTOR = 2.0  # [D] "its best replication ≈ RND": within a factor 2 of RND's best
STRONG, MODERATE, SIGNIFICANT = 1e-5, 1e-3, 0.05  # the study's p < 1e-5 and p < 0.001, and the usual 5% level


def _missing(a, *cs) -> list[str]:
    return [c for c in cs if c not in a.conditions]


def _pooled(a, c) -> dict:
    return a.study["pooled_summary"][c]


def _pooled_rows(a, c, lr_index: int | None = None) -> list[int]:
    """The table rows of a condition's replications at every η (or at one)."""
    return [i for i, r in enumerate(a.rows) if r["condition"] == c and lr_index in (None, r["lr_index"])]


def mean_curve_reach(a, rows: list[int]) -> int | None:
    """Trials at the first test where the mean test success over the learnable tasks of these replications
    reaches 95% (their success counts summed: exact), None if it never does."""
    cfg = a.run.cfg
    tasks = list(cfg.world.learnable_tasks)
    n = cfg.protocol.test_trials_per_task
    counts = success_counts(a.run.metrics["test_success"][rows][:, :, tasks], n).sum(axis=(0, 2))
    hit = meets(counts, n * len(tasks) * len(rows))
    return int(a.x_trials[hit.argmax()]) if hit.any() else None


def reach_both_ways(a, c, lr_index: int | None = None) -> tuple[bool, bool, str]:
    """(at least half of the replications reach 95%, their mean curve does, the text of both) for a
    condition pooled over every η (or at one)."""
    rows = _pooled_rows(a, c, lr_index)
    half = float(np.mean([a.rows[i]["reached"] for i in rows]))
    curve = mean_curve_reach(a, rows)
    text = f"{half:.0%} of {len(rows)} reach, mean curve {'at ' + format(curve, ',') if curve else 'never'}"
    return half >= 0.5, curve is not None, text


def _order(a, cs) -> list[str]:
    """Fastest first: lower pooled mean score, then higher final success."""
    return sorted(cs, key=lambda c: (_pooled(a, c)["mean_score"], -_pooled(a, c)["mean_final_success"]))


def _mean(a, c) -> str:
    s = _pooled(a, c)
    return f"{c} {s['mean_score']:,.0f}"


def _family(a, family: str) -> list[str]:
    return [c for c in a.conditions if family_of(c) == family]


def _faster(a, x, y) -> bool:
    """x learns faster than y: lower pooled mean score (equal: higher final success)."""
    sx, sy = _pooled(a, x), _pooled(a, y)
    return (sx["mean_score"], -sx["mean_final_success"]) < (sy["mean_score"], -sy["mean_final_success"])


def _ordered(a, faster: str, slower: str) -> tuple[bool, bool, float]:
    """(faster learns faster than slower, and significantly so: two-sided Mann-Whitney p < 0.05, p) on the
    pooled scores."""
    scores = pooled_scores(a.rows, [faster, slower])
    p = mann_whitney(scores[faster], scores[slower])["p"]
    order = _faster(a, faster, slower)
    return order, order and p < SIGNIFICANT, p


def _ordering_verdict(pairs: list[tuple[bool, bool]]) -> str:
    """An ordering counts where it holds in the study's direction and is significant: every one,
    reproduced; some, partly; none (an ordering that holds without significance included), not."""
    return verdict_of([sig for _, sig in pairs])


def _dunn(test: dict, x: str, y: str) -> float:
    return test["dunn_bonferroni"][x][y] if test.get("dunn_bonferroni") else float("nan")


def _best_of_family(family: str, study_first: str):
    def measure(a) -> Measured:
        cs = _family(a, family)
        if study_first not in cs or len(cs) < 2:
            return not_measured(f"{study_first} and another {family} condition")
        order = _order(a, cs)
        rank = order.index(study_first) + 1
        s = _pooled(a, study_first)
        best_rep = int(min(pooled_scores(a.rows, [study_first])[study_first]))
        ours = (f"{study_first} ranks {rank} of {len(cs)} (pooled mean {s['mean_score']:,.0f}, n = {s['n']}, "
                f"best replication {best_rep:,}); fastest: {', '.join(_mean(a, c) for c in order[:3])}")
        return Measured(ours, verdict_of([rank == 1, rank <= 2]))
    return measure


def _tp_pe_every_replication(a) -> Measured:
    if _missing(a, "PE-TP"):
        return not_measured("PE-TP")
    s = _pooled(a, "PE-TP")
    k = round(s["reached_fraction"] * s["n"])
    return Measured(f"{k} of {s['n']} PE-TP replications (every η) reach 95%", verdict_of([k == s["n"], k >= 0.9 * s["n"]]))


def _never_at_any_lr(a) -> Measured:
    cs = ["PE-SAP", "PE-SP"]
    if _missing(a, *cs):
        return not_measured("PE-SAP, PE-SP")
    parts, checks = [], []
    for c in cs:
        fractions = {j: a.per_lr[(c, j)]["reached_fraction"] for j in range(len(a.lrs)) if (c, j) in a.per_lr}
        j = max(fractions, key=fractions.get)
        reach = {k: reach_both_ways(a, c, k) for k in fractions}
        parts.append(f"{c}: at its best η ({lr_label(a.lrs, j)}) {reach[j][2]}; η at which half reach: "
                     f"{sum(r[0] for r in reach.values())} of {len(reach)}, the mean curve: "
                     f"{sum(r[1] for r in reach.values())}")
        checks += [not any(r[0] for r in reach.values()), not any(r[1] for r in reach.values())]
    return Measured("; ".join(parts), verdict_of(checks))


def _td_predictors_reach_slower(a) -> Measured:
    cs = ["PE-SAP-TD", "PE-SP-TD"]
    if _missing(a, "PE-TP", *cs):
        return not_measured("PE-TP, PE-SAP-TD, PE-SP-TD")
    tests = {c: _ordered(a, "PE-TP", c) for c in cs}
    reach = {c: reach_both_ways(a, c) for c in cs}
    ours = "; ".join(f"{c} {reach[c][2]}, mean {_pooled(a, c)['mean_score']:,.0f} "
                     f"(vs PE-TP Mann-Whitney p = {tests[c][2]:.2g})" for c in cs)
    checks = [reach[c][k] and tests[c][1] for c in cs for k in (0, 1)]  # reaches (each way), significantly slower
    return Measured(f"{ours}; PE-TP {_pooled(a, 'PE-TP')['mean_score']:,.0f}; n = {_pooled(a, 'PE-TP')['n']} each",
                    verdict_of(checks))


def _lr_spread(a, c) -> float:
    means = [a.per_lr[(c, j)]["mean_score"] for j in range(len(a.lrs)) if (c, j) in a.per_lr]
    return max(means) - min(means)


def _sp_td_more_sensitive(a) -> Measured:
    if _missing(a, "PE-SAP-TD", "PE-SP-TD") or len(a.lrs) < 2:
        return not_measured("PE-SAP-TD, PE-SP-TD at several η")
    sp, sap = _lr_spread(a, "PE-SP-TD"), _lr_spread(a, "PE-SAP-TD")
    return Measured(f"range of the per-η mean score over {len(a.lrs)} η: PE-SP-TD {sp:,.0f}, PE-SAP-TD {sap:,.0f}",
                    verdict_of([sp > sap]))


def _kb_and_rnd_below(a) -> Measured:
    if _missing(a, "PE-KB", "RND"):
        return not_measured("PE-KB, RND")
    kb, rnd = _pooled(a, "PE-KB"), _pooled(a, "RND")
    reach = {c: reach_both_ways(a, c) for c in ("PE-KB", "RND")}
    ours = (f"final success PE-KB {kb['mean_final_success']:.1%} ({reach['PE-KB'][2]}), "
            f"RND {rnd['mean_final_success']:.1%} ({reach['RND'][2]})")
    return Measured(ours, verdict_of([not reach["PE-KB"][0], not reach["PE-KB"][1], not reach["RND"][0],
                                      not reach["RND"][1], rnd["mean_final_success"] > kb["mean_final_success"]]))


def _kw_text(test: dict) -> str:
    k = test.get("kruskal")
    return f"Kruskal-Wallis H = {k['H']:.1f}, p = {k['p']:.2g}" if k else f"no test ({test.get('note')})"


def _pe_kw(a) -> Measured:
    cs = ["PE-TP", "PE-SAP-TD", "PE-SP-TD"]
    if _missing(a, *cs):
        return not_measured(", ".join(cs))
    test = kruskal_dunn(pooled_scores(a.rows, cs))
    if not test.get("kruskal"):
        return Measured(_kw_text(test), verdict_of([False]))
    pairs = {f"{x}/{y}": _dunn(test, x, y) for i, x in enumerate(cs) for y in cs[i + 1:]}
    ours = f"{_kw_text(test)} (n = {_pooled(a, cs[0])['n']} each); Dunn " + ", ".join(f"{k} {p:.2g}" for k, p in pairs.items())
    strong = test["kruskal"]["p"] < STRONG
    return Measured(ours, verdict_of([strong and all(p < STRONG for p in pairs.values()),
                                      test["kruskal"]["p"] < SIGNIFICANT]))


def _tp_pei_best(a) -> Measured:
    m = _best_of_family("PEI", "PEI-TP")(a)
    if m.verdict != NOT_MEASURED and 0.05 in a.lrs and 0.05 in a.lrs and ("PEI-TP", a.lrs.index(0.05)) in a.per_lr:
        s = a.per_lr[("PEI-TP", a.lrs.index(0.05))]
        m = m._replace(ours=f"{m.ours}; at η = 0.05: {s['mean_score']:,.0f} (n = {s['n']})")
    return m


def _cb_pei_reach(a) -> Measured:
    cs = [f"PEI-{p}" for p in COMPETENCE_PREDICTORS if f"PEI-{p}" in a.conditions]
    if not cs:
        return not_measured("a competence-based PEI condition")
    reach = {c: reach_both_ways(a, c) for c in cs}
    ours = "; ".join(f"{c} {reach[c][2]}" for c in cs)
    return Measured(ours, verdict_of([x for c in cs for x in reach[c][:2]]))


def _pei_vs_pe(predictors: tuple[str, ...], pei_faster: bool):
    def measure(a) -> Measured:
        pairs = [(f"PEI-{p}", f"PE-{p}") for p in predictors if not _missing(a, f"PEI-{p}", f"PE-{p}")]
        if not pairs:
            return not_measured("a PE condition and its PEI version")
        parts, orderings = [], []
        for pei, pe in pairs:
            order, sig, p = _ordered(a, pei, pe) if pei_faster else _ordered(a, pe, pei)
            parts.append(f"{pei} {_pooled(a, pei)['mean_score']:,.0f} vs {pe} {_pooled(a, pe)['mean_score']:,.0f} "
                         f"(Mann-Whitney p = {p:.2g})")
            orderings.append((order, sig))
        return Measured(f"pooled means, n = {_pooled(a, pairs[0][0])['n']} each: " + "; ".join(parts),
                        _ordering_verdict(orderings))
    return measure


def _kb_pei_worst(a) -> Measured:
    cs = _family(a, "PEI")
    if "PEI-KB" not in cs or len(cs) < 2 or "RND" not in a.conditions:
        return not_measured("PEI-KB, another PEI condition and RND")
    order = _order(a, cs)
    best_kb = int(min(pooled_scores(a.rows, ["PEI-KB"])["PEI-KB"]))
    rnd = pooled_scores(a.rows, ["RND"])["RND"]
    ratio = best_kb / max(int(rnd.min()), 1)
    like = 1 / BEST_REPLICATION_FACTOR <= ratio <= BEST_REPLICATION_FACTOR
    ours = (f"PEI-KB ranks {order.index('PEI-KB') + 1} of {len(cs)} (pooled mean {_pooled(a, 'PEI-KB')['mean_score']:,.0f}); "
            f"its best replication {best_kb:,}, RND's {int(rnd.min()):,} ({ratio:.2f}×; ≈: within "
            f"{BEST_REPLICATION_FACTOR:g}×; RND's median {np.median(rnd):,.0f})")
    return Measured(ours, verdict_of([order[-1] == "PEI-KB", like]))


def _pei_family_test(a) -> dict | None:
    return a.study["pooled_family_tests"].get("PEI")


def _pei_kw_vs_kb(a) -> Measured:
    test = _pei_family_test(a)
    cb = [f"PEI-{p}" for p in COMPETENCE_PREDICTORS if f"PEI-{p}" in a.conditions]
    if not test or "PEI-KB" not in a.conditions or not cb or not test.get("kruskal"):
        return not_measured("PEI-KB and a competence-based PEI condition")
    p_cb = {c: _dunn(test, c, "PEI-KB") for c in cb}
    checks = [test["kruskal"]["p"] < STRONG] + [p < STRONG for p in p_cb.values()]
    td = ""
    if "TD" in test["groups"]:
        p_td = _dunn(test, "TD", "PEI-KB")
        checks.append(p_td < MODERATE)
        td = f"; TD vs PEI-KB {p_td:.2g}"
    ours = (f"{_kw_text(test)} over {', '.join(test['groups'])}; Dunn vs PEI-KB: "
            + ", ".join(f"{c} {p:.2g}" for c, p in p_cb.items()) + td)
    return Measured(ours, verdict_of(checks))


def _pei_tp_vs_others(a) -> Measured:
    test = _pei_family_test(a)
    cb = [f"PEI-{p}" for p in COMPETENCE_PREDICTORS if f"PEI-{p}" in a.conditions]
    if not test or "PEI-TP" not in cb or len(cb) < 3 or not test.get("dunn_bonferroni"):
        return not_measured("PEI-TP and two other competence-based PEI conditions")
    others = [c for c in cb if c != "PEI-TP"]
    wanted = {c: (MODERATE if c == "PEI-SAP-TD" else STRONG) for c in others}
    tp = {c: _dunn(test, "PEI-TP", c) for c in others}
    rest = {f"{x}/{y}": _dunn(test, x, y) for i, x in enumerate(others) for y in others[i + 1:]}
    # the study's TP-PEI is the best PEI signal: it differs from the others by being faster
    faster = {c: _faster(a, "PEI-TP", c) for c in others}
    checks = [tp[c] < wanted[c] and faster[c] for c in others] + [p >= SIGNIFICANT for p in rest.values()]
    ours = ("Dunn PEI-TP vs " + ", ".join(f"{c[4:]} {p:.2g} ({'faster' if faster[c] else 'slower'})" for c, p in tp.items())
            + f"; other pairs: {sum(p >= SIGNIFICANT for p in rest.values())} of {len(rest)} not significant "
            f"(p ≥ {SIGNIFICANT:g})")
    return Measured(ours, verdict_of([all(checks), sum(checks) >= len(checks) / 2]))


def _td_like_cb_pei(a) -> Measured:
    """"Like" as an equivalence rule: TD does not differ significantly (Dunn, Bonferroni, in the PEI family's
    test, where TD is a reference) from each competence-based PEI signal; every such pair counts."""
    test = _pei_family_test(a)
    cb = [f"PEI-{p}" for p in COMPETENCE_PREDICTORS if f"PEI-{p}" in a.conditions]
    if "TD" not in a.conditions or not cb or not test or not test.get("dunn_bonferroni"):
        return not_measured("TD and a competence-based PEI condition")
    means = [_pooled(a, c)["mean_score"] for c in cb]
    td = _pooled(a, "TD")
    p = {c: _dunn(test, "TD", c) for c in cb}
    ours = (f"TD {td['mean_score']:,.0f} ({reach_both_ways(a, 'TD')[2]}); competence-based PEI "
            f"{min(means):,.0f}-{max(means):,.0f}; Dunn TD vs " + ", ".join(f"{c[4:]} {v:.2g}" for c, v in p.items())
            + f" (like: p ≥ {SIGNIFICANT:g})")
    return Measured(ours, verdict_of([v >= SIGNIFICANT for v in p.values()]))


def _normalised_entropy(p: np.ndarray) -> float:
    p = p / p.sum()
    nz = p[p > 0]
    return float(-(nz * np.log(nz)).sum() / np.log(p.size))


def _selection_shares(a, c) -> np.ndarray:
    """[tests, tasks] share of the training selections per block, mean over the condition's best-η
    replications."""
    return selection_fractions(a.run.metrics["train_selections"][a.rows_of(c, a.best[c])]).mean(axis=0)


def _almost_uniform(selections: np.ndarray) -> tuple[bool, np.ndarray]:
    """(every task's share of these selections [tasks] lies within a factor UNIFORM_FACTOR of uniform, the
    shares)."""
    share = selections / selections.sum()
    uniform = 1 / share.size
    return bool(uniform / UNIFORM_FACTOR <= share.min() and share.max() <= uniform * UNIFORM_FACTOR), share


def _tp_selection_sequence(a) -> Measured:
    if "PE-TP" not in a.conditions or a.run.metrics["train_selections"].shape[2] < 8:
        return not_measured("PE-TP over 8 tasks")
    share = _selection_shares(a, "PE-TP")
    easy, hard = share[:, list(EASY_TASKS)].sum(axis=1), share[:, list(DIFFICULT_TASKS)].sum(axis=1)
    t_easy, t_hard = int(a.x_trials[easy.argmax()]), int(a.x_trials[hard.argmax()])
    tail = max(1, len(share) // 10)
    h_end = _normalised_entropy(share[-tail:].sum(axis=0))
    ours = (f"PE-TP (η = {a.label('PE-TP')}): easy tasks' share peaks at {t_easy:,} trials ({easy.max():.0%}), the "
            f"difficult tasks' at {t_hard:,} ({hard.max():.0%}); last tenth: selection entropy {h_end:.2f} of 1")
    spread, share_end = _almost_uniform(share[-tail:].sum(axis=0))
    return Measured(ours + f", shares {share_end.min():.1%}-{share_end.max():.1%}", verdict_of([t_easy < t_hard, spread]))


def _kb_uniform(a) -> Measured:
    """Both KB conditions (PE-KB, PEI-KB) at their best η: "almost uniform" where every task's share of the
    training selections lies within a factor UNIFORM_FACTOR of 1/8 (the entropy is shown beside)."""
    cs = [c for c in ("PE-KB", "PEI-KB") if c in a.conditions]
    if not cs or a.run.metrics["train_selections"].shape[2] < 8:
        return not_measured("PE-KB or PEI-KB over 8 tasks")
    parts, checks = [], []
    for c in cs:
        share = _selection_shares(a, c).sum(axis=0)
        uniform, top = _almost_uniform(share)
        checks.append(uniform)
        parts.append(f"{c} (η = {a.label(c)}): task shares {top.min():.1%}-{top.max():.1%}, entropy "
                     f"{_normalised_entropy(share):.2f} of 1")
    return Measured("; ".join(parts) + f" (almost uniform: every share within {UNIFORM_FACTOR:g}× of "
                    f"{1 / 8:.1%})", verdict_of(checks))


FINDINGS = [
    Finding("pe_tp_best", "TP-PE is the best PE signal", "mean ≈ 130,000 trials over all η; best replication ≈ 50,000",
            _best_of_family("PE", "PE-TP")),
    Finding("pe_tp_every_replication", "every TP-PE replication reaches 95%", "its worst replication reaches 95%",
            _tp_pe_every_replication),
    Finding("pe_sap_sp_never", "SAP-PE and SP-PE never reach 95%", "at no η", _never_at_any_lr),
    Finding("pe_td_reach_slower", "SAP-TD-PE and SP-TD-PE reach 95%, slower than TP-PE", "both reach",
            _td_predictors_reach_slower),
    Finding("pe_sp_td_sensitive", "SP-TD-PE is more sensitive to η than SAP-TD-PE", "(ordering only)", _sp_td_more_sensitive),
    Finding("pe_kb_rnd", "KB-PE and RND do not reach 95% on average; RND ends above KB-PE", "KB-PE ≈ 91%, RND ≈ 93% final",
            _kb_and_rnd_below),
    Finding("pe_kw", "TP-PE, SAP-TD-PE and SP-TD-PE differ", "Kruskal-Wallis p < 1e-5; every pair p < 1e-5", _pe_kw),
    Finding("pei_tp_best", "TP-PEI is the best PEI signal", "≈ 150,000 at η = 0.05", _tp_pei_best),
    Finding("pei_cb_reach", "every competence-based PEI signal reaches 95%", "SAP, SP, SAP-TD, SP-TD, TP", _cb_pei_reach),
    Finding("pei_sap_sp_improve", "SAP-PEI and SP-PEI improve on their PE versions", "(ordering only)",
            _pei_vs_pe(("SAP", "SP"), pei_faster=True)),
    Finding("pei_slower", "TP, SAP-TD and SP-TD are slower with PEI than with PE", "(ordering only)",
            _pei_vs_pe(("TP", "SAP-TD", "SP-TD"), pei_faster=False)),
    Finding("pei_kb_worst", "KB-PEI is the worst PEI signal", "its best replication ≈ RND", _kb_pei_worst),
    Finding("pei_kw_kb", "the PEI signals differ; every competence-based one beats KB-PEI",
            "Kruskal-Wallis p < 1e-5; CB vs KB-PEI p < 1e-5; TD vs KB-PEI p < 0.001", _pei_kw_vs_kb),
    Finding("pei_tp_vs_others", "TP-PEI differs from the other competence-based PEI signals, which do not differ",
            "p < 1e-5 (SAP-TD p < 0.001); other pairs not significant", _pei_tp_vs_others),
    Finding("td_like_cb_pei", "TD performs like the competence-based PEI signals", "(ordering only)", _td_like_cb_pei),
    Finding("selection_tp", "TP selects the easy tasks briefly, then the difficult ones, then almost uniformly",
            "(from the study's selection figures)", _tp_selection_sequence),
    Finding("selection_kb", "KB selects the 8 tasks almost uniformly", "(from the study's selection figures)",
            _kb_uniform),
]

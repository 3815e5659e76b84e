"""Statistics: Kruskal-Wallis across groups, then Dunn's post-hoc test with Bonferroni correction."""

from __future__ import annotations

import numpy as np
import scikit_posthocs as sp
from scipy import stats


def kruskal_dunn(groups: dict[str, np.ndarray]) -> dict:
    """Kruskal-Wallis H test over the groups, and pairwise Dunn p-values (Bonferroni-adjusted)."""
    names = list(groups)
    if len(names) < 2:
        return {"groups": names, "kruskal": None, "dunn_bonferroni": None,
                "note": "fewer than two groups: no test"}
    samples = [np.asarray(groups[n], float) for n in names]
    if all(np.all(s == samples[0][0]) for s in samples):
        return {"groups": names, "kruskal": None, "dunn_bonferroni": None, "note": "all values identical"}
    h, p = stats.kruskal(*samples)
    dunn = sp.posthoc_dunn(samples, p_adjust="bonferroni")
    matrix = np.asarray(dunn, float)
    return {"groups": names, "kruskal": {"H": float(h), "p": float(p), "df": len(names) - 1},
            "dunn_bonferroni": {a: {b: float(matrix[i, j]) for j, b in enumerate(names)} for i, a in enumerate(names)}}


def paired_rise(before: np.ndarray, after: np.ndarray) -> dict:
    """Did the values rise? Mean before and after, and a one-sided Wilcoxon signed-rank test of after − before
    over the pairs (a replication's success at its first and at its last test)."""
    before, after = np.asarray(before, float), np.asarray(after, float)
    out = {"n": int(before.size), "mean_before": float(before.mean()), "mean_after": float(after.mean()),
           "rose": int(np.sum(after > before)), "fell": int(np.sum(after < before))}
    if not np.any(after != before):
        return {**out, "wilcoxon": None, "note": "no replication changed"}
    w = stats.wilcoxon(after, before, alternative="greater")
    return {**out, "wilcoxon": {"statistic": float(w.statistic), "p": float(w.pvalue), "alternative": "greater"}}


def mann_whitney(x: np.ndarray, y: np.ndarray) -> dict:
    """Two-sided Mann-Whitney U test of two independent samples (p = 1 when every value is equal)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if np.all(np.concatenate([x, y]) == x[0]):
        return {"U": float(x.size * y.size / 2), "p": 1.0}
    u = stats.mannwhitneyu(x, y, alternative="two-sided")
    return {"U": float(u.statistic), "p": float(u.pvalue)}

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

"""A user's own signals ranked against the other conditions (docs/add_a_signal.md), with the study's statistics.

The other conditions are the run's own and those of the runs its report_with.toml names under ``[rank_with]``
(e.g. the committed 14-condition run of the same layout), so that a user signal run alone at the study's scale is
ranked without copying that run's metrics. Scores are pooled over every η, as the study tests them (models.md
§3.5; TD, RND and predictor-less user signals have their own replications), then one Kruskal-Wallis over every
condition and Dunn's test (Bonferroni) of each user signal against each other condition.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats as sps  # noqa: E402

from imjax.analysis.ch4_companions import config_differences  # noqa: E402
from imjax.analysis.ch4_scores import is_user_condition, score_table  # noqa: E402
from imjax.analysis.run_info import save_figure  # noqa: E402
from imjax.analysis.score_plots import CENSORED_BAR, CENSORED_HATCH, THOUSANDS  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402

ALPHA = 0.05  # Dunn's (Bonferroni-adjusted) p below which two conditions differ
USER_COLOUR, OTHER_COLOUR = "tab:orange", "tab:purple"
# the keys in which a run ranked beside this one may differ: what the conditions are and how they ran
MAY_DIFFER = ("conditions", "signals", "replications", "replications_no_predictor", "predictor.lrs")


def rank_rows(a) -> tuple[list[dict], dict[str, str]]:
    """The score rows of this run and of its [rank_with] runs (their conditions not already here), and where
    each condition comes from (label of its run; "this run")."""
    rows, source = list(a.rows), {c: "this run" for c in a.conditions}
    for label, run in a.run.companions.get("rank_with", {}).items():
        differ = [k for k in config_differences(a.run.cfg, run.cfg) if not k.startswith(MAY_DIFFER)]
        if differ:
            raise ValueError(f"report_with.toml: rank_with.{label} ({run.run_dir}) differs from this run in "
                             f"{', '.join(differ)}; its conditions cannot be ranked beside this run's")
        for r in score_table(run.cfg, run.metrics, run.table):
            if r["condition"] not in source or source[r["condition"]] == label:
                source.setdefault(r["condition"], label)
                rows.append(r)
    return rows, source


def ranking(a) -> dict | None:
    """Each user signal of the run against every other condition (None where the run has no user signal)."""
    users = [c for c in a.conditions if is_user_condition(c)]
    if not users:
        return None
    rows, source = rank_rows(a)
    conditions = list(source)
    pooled = {c: np.array([r["score"] for r in rows if r["condition"] == c], float) for c in conditions}
    reached = {c: float(np.mean([r["reached"] for r in rows if r["condition"] == c])) for c in conditions}
    test = kruskal_dunn(pooled)
    ranks = sps.rankdata(np.concatenate([pooled[c] for c in conditions]))
    bounds = np.cumsum([0] + [len(pooled[c]) for c in conditions])
    mean_rank = {c: float(ranks[bounds[i]:bounds[i + 1]].mean()) for i, c in enumerate(conditions)}
    order = sorted(conditions, key=lambda c: (pooled[c].mean(), -reached[c]))
    summary = {c: {"n": int(pooled[c].size), "mean_score": float(pooled[c].mean()),
                   "median_score": float(np.median(pooled[c])), "reached_fraction": reached[c],
                   "mean_rank": mean_rank[c], "rank": order.index(c) + 1,
                   "source": source[c]} for c in conditions}
    versus = {}
    for u in users:
        versus[u] = {}
        for c in conditions:
            if c == u:
                continue
            p = test["dunn_bonferroni"][u][c] if test["dunn_bonferroni"] else 1.0
            verdict = "like" if p >= ALPHA else ("faster" if mean_rank[u] < mean_rank[c] else "slower")
            versus[u][c] = {"dunn_p": float(p), "verdict": verdict}
    return {"users": users, "order": order, "summary": summary, "kruskal": test["kruskal"], "versus": versus,
            "cap": a.cap}


def markdown_lines(r: dict) -> list[str]:
    """The report's section "Your signals against the others"."""
    users, s = r["users"], r["summary"]
    kw = r["kruskal"]
    sources = sorted({v["source"] for v in s.values()} - {"this run"})
    L = ["## Your signals against the others", "",
         f"Every condition's replications at every η pooled (as the study tests them), {len(s)} conditions"
         + (f" (the others from {', '.join(f'`{x}`' for x in sources)}, report_with.toml's rank_with)" if sources else "")
         + ". Rank 1 is the lowest mean trials to 95% (censored at the cap, "
         f"{r['cap']:,}). " + (f"Kruskal-Wallis over all of them: H = {kw['H']:.1f}, df = {kw['df']}, p = {kw['p']:.2g}; "
                               f"then Dunn's test (Bonferroni) of each of your signals against each other condition: "
                               f"faster / slower where p < {ALPHA} (by mean rank), like otherwise."
                               if kw else "No Kruskal-Wallis test (all scores equal, or one condition), so no Dunn's "
                               "test: every verdict is \"like\"."), "",
         "| condition | rank | n | mean trials to 95% | median | reached 95% | "
         + " | ".join(f"vs `{u}`" for u in users) + " |",
         "|---|---|---|---|---|---|" + "---|" * len(users)]
    for c in r["order"]:
        x = s[c]
        cells = []
        for u in users:
            if c == u:
                cells.append("(this signal)")
            else:
                v = r["versus"][u][c]
                cells.append(f"{v['verdict']} (p = {v['dunn_p']:.2g})")
        name = f"**{c}**" if c in users else c
        L.append(f"| {name} | {x['rank']} | {x['n']} | {x['mean_score']:,.0f} | {x['median_score']:,.0f} | "
                 f"{x['reached_fraction']:.0%} | " + " | ".join(cells) + " |")
    L += ["", "A verdict reads \"the signal of the column is … than the condition of the row\".", "",
          "![user ranking](figures/user_signals_ranking.png)", ""]
    return L


def figure(r: dict, fig_dir: Path) -> None:
    """Every condition's mean trials to 95% (every η pooled), your signals in orange."""
    order, s, cap = r["order"], r["summary"], r["cap"]
    fig, ax = plt.subplots(figsize=(9, 0.36 * len(order) + 1.6))
    for i, c in enumerate(order):
        bar = ax.barh(i, s[c]["mean_score"], color=USER_COLOUR if c in r["users"] else OTHER_COLOUR)[0]
        if s[c]["reached_fraction"] < 1.0:
            bar.set_hatch(CENSORED_HATCH)
            bar.set_edgecolor("white")
    ax.set_yticks(range(len(order)))
    ax.set_yticklabels([f"{c} (n={s[c]['n']})" for c in order], fontsize=8)
    for t, c in zip(ax.get_yticklabels(), order):
        if c in r["users"]:
            t.set_fontweight("bold")
    ax.invert_yaxis()
    ax.axvline(cap, color="gray", ls=":")
    ax.set_xlim(0, 1.05 * cap)
    ax.xaxis.set_major_formatter(THOUSANDS)
    ax.set_xlabel("mean trials to 95%, every η pooled (cap dotted: never)")
    ax.barh([np.nan], [np.nan], color=USER_COLOUR, label="your signals")
    ax.barh([np.nan], [np.nan], color=OTHER_COLOUR, label="the other conditions")
    ax.barh([np.nan], [np.nan], color="0.5", hatch=CENSORED_HATCH, edgecolor="white", label=CENSORED_BAR)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.5 / (0.77 * fig.get_figheight())), ncol=3,
              frameon=False)  # below the axis label, clear of the bars
    ax.set_title("Your signals ranked among the conditions (rank 1 at the top)", fontsize=10)
    save_figure(fig, fig_dir / "user_signals_ranking.png", 120)

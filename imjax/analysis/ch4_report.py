"""Chapter-4 outputs (models.md §3.5): scores.csv, stats.json, figures/*.png and report.md.

``write_report`` computes the scores and statistics once (``Analysis``), then each figure is one
function of it and ``markdown`` builds report.md. Conditions appear in the order of the run's
replication table; learning rates are joined by their index in the config's ``predictor.lrs``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis import ch4_companions, ch4_study, ch4_user, study_table  # noqa: E402
from imjax.analysis.ch4_scores import (  # noqa: E402
    NO_LR,
    NO_PREDICTOR,
    best_lrs,
    family_of,
    family_tests,
    held_out_best_lrs,
    is_user_condition,
    learnable_success,
    lr_label,
    pooled_scores,
    score_table,
    selection_fractions,
    table_rows,
)
from imjax.analysis.run_info import device_text, git_commit_text, output_dirs, save_figure, wall_time_text, write_markdown  # noqa: E402
from imjax.analysis.score_plots import (  # noqa: E402
    CENSORED_BAR,
    CENSORED_HATCH,
    FINAL_NOTE,
    THOUSANDS,
    censored_counts,
    legend_room,
    score_axis,
    score_bars,
    score_boxplot,
)
from imjax.analysis.scores import censoring_text, trials_covered  # noqa: E402
from imjax.analysis.stats import kruskal_dunn, paired_rise  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402
from imjax.envs import arm2d  # noqa: E402


def _summary(rs, cap) -> dict:
    s = np.array([r["score"] for r in rs])
    f = np.array([r["final_success"] for r in rs])
    reached = np.array([r["reached"] for r in rs])
    return {"n": len(rs), "mean_score": float(s.mean()), "sd_score": float(s.std(ddof=1)) if len(s) > 1 else 0.0,
            "median_score": float(np.median(s)), "reached_fraction": float(np.mean(reached)),
            "mean_final_success": float(f.mean())}


class Analysis(NamedTuple):
    """Scores and statistics of a chapter-4 run, shared by every figure and the markdown."""

    run: SavedRun
    cap: int
    rows: list[dict]  # score_table
    conditions: list[str]  # in table order
    best: dict[str, int]  # condition -> best lr index
    summary: dict[str, dict]  # condition -> _summary at its best lr
    per_lr: dict[tuple[str, int], dict]  # (condition, lr index) -> _summary
    reaching: list[str]  # conditions reaching 95% in at least half of their best-lr replications
    groups: dict[str, np.ndarray]  # reaching condition -> its best-lr scores
    test: dict  # kruskal_dunn over groups
    ranking: list[str]
    x_trials: np.ndarray  # trial count at each test
    rise: dict  # "all": paired_rise over every best-η replication; condition -> its paired_rise
    study: dict  # the study's analysis: pooled over every η, tests per family; and the held-out best η

    @property
    def lrs(self):
        return self.run.cfg.predictor.lrs

    def label(self, c: str) -> str:
        return lr_label(self.lrs, self.best[c])

    def eta(self, c: str, sep: str = "=") -> str:
        """'η=0.05' at a condition's best η, 'no η' for one without a predictor (TD, RND, some user signals)."""
        return "no η" if self.best[c] == NO_LR else f"η{sep}{self.label(c)}"

    def rows_of(self, c: str, lr_index: int) -> list[int]:
        """Table indices of a condition's replications at one learning rate."""
        return table_rows(self.run.table, c, lr_index)

    def family_with_references(self, family: str) -> list[str]:
        """The conditions of a family (PE, PEI or the user's signals), then TD and RND where present."""
        return [c for c in self.conditions if family_of(c) == family] + [c for c in NO_PREDICTOR if c in self.conditions]

    @property
    def predictor_conditions(self) -> list[str]:
        """The conditions with a learning rate η (a predictor)."""
        return [c for c in self.conditions if self.best[c] != NO_LR]

    @property
    def panel_width(self) -> float:
        """Inches per family panel: room for each bar's two- or three-line label."""
        return max(6.5, 0.8 * max(len(self.family_with_references(f)) for f in self.families))

    @property
    def families(self) -> list[str]:
        """PE, PEI and the user's signals, those of them with a condition in the run (one panel each)."""
        return [f for f in FAMILY_TITLES if any(family_of(c) == f for c in self.conditions)] or ["PE"]


FAMILY_TITLES = {"PE": "PE signals", "PEI": "PEI signals", "user": "your signals"}


def tick(c: str) -> str:
    """A condition's axis label: its PEI mode, where it names one (``PEI-TP:signed``), on a line of its own."""
    return c.replace(":", "\n")


def analyse(run: SavedRun) -> Analysis:
    cfg, metrics, table = run.cfg, run.metrics, run.table
    tps = cfg.protocol.trials_per_segment
    cap = trials_covered(metrics["test_success"], tps)
    rows = score_table(cfg, metrics, table)
    conditions = list(dict.fromkeys(r["condition"] for r in table))
    best = best_lrs(rows, conditions)
    summary = {c: _summary([r for r in rows if r["condition"] == c and r["lr_index"] == best[c]], cap) for c in conditions}
    per_lr: dict[tuple[str, int], list] = {}
    for r in rows:
        per_lr.setdefault((r["condition"], r["lr_index"]), []).append(r)
    reaching = [c for c in conditions if summary[c]["reached_fraction"] >= 0.5]
    groups = {c: np.array([r["score"] for r in rows if r["condition"] == c and r["lr_index"] == best[c]]) for c in reaching}
    ranking = sorted(conditions, key=lambda c: (summary[c]["mean_score"], -summary[c]["mean_final_success"]))
    return Analysis(run, cap, rows, conditions, best, summary, {k: _summary(v, cap) for k, v in per_lr.items()}, reaching,
                    groups, kruskal_dunn(groups), ranking, (np.arange(metrics["test_success"].shape[1]) + 1) * tps,
                    learning_rise(cfg, metrics, table, best), studys_analysis(cfg, rows, conditions, cap))


def studys_analysis(cfg, rows: list[dict], conditions: list[str], cap: int) -> dict:
    """The study's view (every learning rate pooled; Kruskal-Wallis and Dunn within PE and within PEI) and
    the best η chosen on the first half of the replications, summarised on the other half (ch4_scores)."""
    pooled = pooled_scores(rows, conditions)
    n_choose = cfg.replications // 2
    chosen, held_out = held_out_best_lrs(rows, conditions, n_choose)
    return {"pooled_summary": {c: _summary([r for r in rows if r["condition"] == c], cap) for c in conditions},
            "pooled_family_tests": family_tests(pooled),
            "held_out": {"chosen_on_reps_below": n_choose, "best_lr_index": chosen,
                         "summary": {c: _summary(held_out[c], cap) for c in conditions if held_out[c]}}}


def learning_rise(cfg, metrics: dict, table: list[dict], best: dict[str, int]) -> dict:
    """Mean test success over the learnable tasks at the first and the last test, per condition (best η)
    and over all of them, with a one-sided Wilcoxon signed-rank test of the rise (analysis/stats.py)."""
    success = learnable_success(cfg, metrics)  # [rows, tests]
    rows = {c: table_rows(table, c, best[c]) for c in best}
    every = [i for c in best for i in rows[c]]
    return {"all": paired_rise(success[every, 0], success[every, -1]),
            **{c: paired_rise(success[idx, 0], success[idx, -1]) for c, idx in rows.items()}}


# -- numbers -------------------------------------------------------------------------------------


def write_numbers(a: Analysis, run_dir: Path, beside: dict) -> None:
    """scores.csv (one row per replication) and stats.json (with ``beside``: the study-vs-imjax rows and
    the PEI-mode numbers: beside_the_run)."""
    io.write_csv(run_dir / "scores.csv", [{"condition": r["condition"], "lr": lr_label(a.lrs, r["lr_index"]),
                                           "rep": r["rep"], "score": r["score"], "reached": int(r["reached"]),
                                           "final_success": r["final_success"]} for r in a.rows])
    stats = {"criterion": "first test with mean success over the learnable tasks >= 0.95",
             "cap": a.cap, "best_lr": {c: a.label(c) for c in a.conditions}, "summary_best_lr": a.summary,
             "summary_per_lr": {f"{c}|{lr_label(a.lrs, i)}": s for (c, i), s in a.per_lr.items()},
             "conditions_reaching_95": a.reaching, "kruskal_wallis_dunn": a.test, "learning_rise_best_lr": a.rise,
             "studys_analysis": a.study, "study_vs_imjax": beside["comparison"],
             **({"pei_modes": beside["pei_modes"]} if beside["pei_modes"] else {}),
             **({"user_signals": beside["user_ranking"]} if beside["user_ranking"] else {}),
             "pei_mode": a.run.cfg.predictor.pei_mode}
    io.write_json(run_dir / "stats.json", stats)


# -- figures (each: fig_dir -> the file written) ---------------------------------------------------


def figure_trials_to_95_by_condition(a: Analysis, fig_dir: Path) -> None:
    """Mean trials to 95% per condition at its best η, PE and PEI panels (+ TD, RND)."""
    fig, axes = plt.subplots(1, len(a.families), figsize=(a.panel_width * len(a.families), 4.8), sharey=True, squeeze=False)
    for ax, sig in zip(axes[0], a.families):
        cs = a.family_with_references(sig)
        score_bars(ax, cs, a.summary, a.cap)
        ax.set_xticks(range(len(cs)))
        ax.set_xticklabels([f"{tick(c)}\n({a.eta(c)})" for c in cs], fontsize=7)
        ax.set_title(f"{FAMILY_TITLES[sig]}: mean trials to 95% ± SD (best η)")
    axes[0, 0].set_ylabel(f"trials ({FINAL_NOTE})", fontsize=8)
    legend_room(axes[0, 0], a.summary, a.cap)
    save_figure(fig, fig_dir / "trials_to_95_by_condition.png", 120)


def figure_study_pooled_by_family(a: Analysis, fig_dir: Path) -> None:
    """The study's view (its figures 4.4-4.5, 4.10-4.11): trials to 95% pooled over every η, per family
    (+ TD, RND): bars of the mean ± SD (final success printed where not every replication reached 95%) and
    box plots of every replication's score."""
    pooled = a.study["pooled_summary"]
    scores = pooled_scores(a.rows, a.conditions)
    fig, axes = plt.subplots(2, len(a.families), figsize=(a.panel_width * len(a.families), 8.5), sharey=True, squeeze=False)
    for col, family in enumerate(a.families):
        cs = a.family_with_references(family)
        bars_ax, box_ax = axes[0, col], axes[1, col]
        score_bars(bars_ax, cs, pooled, a.cap)
        box_ax.boxplot([scores[c] for c in cs], showfliers=True, flierprops={"markersize": 2})
        score_axis(box_ax, a.cap)
        censored_counts(box_ax, range(1, len(cs) + 1), [[r["reached"] for r in a.rows if r["condition"] == c]
                                                         for c in cs], a.cap)
        for ax in (bars_ax, box_ax):
            ax.set_xticks(range(len(cs)) if ax is bars_ax else range(1, len(cs) + 1))
            ax.set_xticklabels([f"{tick(c)}\n(n={pooled[c]['n']})" for c in cs], fontsize=7)
        bars_ax.set_title(f"{FAMILY_TITLES[family]}, every η pooled: mean trials to 95% (± SD)")
        box_ax.set_title(f"{FAMILY_TITLES[family]}, every η pooled: trials to 95% per replication")
    axes[0, 0].set_ylabel(f"trials\n({FINAL_NOTE})", fontsize=8)
    legend_room(axes[0, 0], pooled, a.cap)
    axes[1, 0].set_ylabel("trials (box: quartiles and median; whiskers 1.5 IQR;\n"
                          "dots beyond; cap dotted; k ≥ cap: never reached)", fontsize=8)
    save_figure(fig, fig_dir / "study_pooled_by_family.png", 110)


def figure_trials_to_95_by_lr(a: Analysis, fig_dir: Path) -> None:
    """Mean trials to 95% per predictor learning rate."""
    conds = a.predictor_conditions
    fig, ax = plt.subplots(figsize=(14, 5))
    width = 0.8 / max(len(a.lrs), 1)
    for j, lr in enumerate(a.lrs):
        cells = [a.per_lr.get((c, j), {"mean_score": np.nan, "reached_fraction": 1.0}) for c in conds]
        bars = ax.bar(np.arange(len(conds)) + j * width, [x["mean_score"] for x in cells], width,
                      color=plt.cm.viridis(j / max(len(a.lrs) - 1, 1)))
        ax.bar([np.nan], [np.nan], color=plt.cm.viridis(j / max(len(a.lrs) - 1, 1)), label=f"η={lr:g}")  # legend only
        for bar, x in zip(bars, cells):
            if x["reached_fraction"] < 1.0:  # censored scores in the mean: a lower bound
                bar.set_hatch(CENSORED_HATCH)
                bar.set_edgecolor("white")
    ax.bar([np.nan], [np.nan], color="0.5", hatch=CENSORED_HATCH, edgecolor="white", label=CENSORED_BAR)
    ax.set_xticks(np.arange(len(conds)) + 0.4 - width / 2)
    ax.set_xticklabels([tick(c) for c in conds], fontsize=8)
    ax.set_ylabel("mean trials to 95% (cap dotted: never)")
    score_axis(ax, a.cap)
    legend_room(ax, {k: v for k, v in a.per_lr.items()}, a.cap)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    ax.set_title("Trials to 95% per predictor learning rate")
    save_figure(fig, fig_dir / "trials_to_95_by_lr.png", 120)


def best_and_worst(a: Analysis) -> dict[str, dict]:
    """Per condition, the best and worst replication at its best η (score, then higher final success)."""
    out = {}
    for c in a.conditions:
        idx = a.rows_of(c, a.best[c])
        order = np.lexsort((-np.array([a.rows[i]["final_success"] for i in idx]), np.array([a.rows[i]["score"] for i in idx])))
        out[c] = {"best": idx[order[0]], "worst": idx[order[-1]]}
    return out


def figure_best_worst(a: Analysis, fig_dir: Path, picks: dict[str, dict]) -> None:
    """Mean test success on the learnable tasks of each condition's best and worst replication (best η);
    the y label on each row's first panel, clear of the tick labels."""
    mean_learn = learnable_success(a.run.cfg, a.run.metrics)
    ncol = min(4, len(a.conditions))  # a run of fewer conditions (a user signal's) gets no empty panels
    nrow = math.ceil(len(a.conditions) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(4 * ncol, 7), 3 * nrow + 0.6 + 0.3 * (ncol < 3)),
                             squeeze=False, sharex=True, sharey=True)
    for ax, c in zip(axes.flat, a.conditions):
        b_i, w_i = picks[c]["best"], picks[c]["worst"]
        for i, which, colour in ((b_i, "best", "tab:green"), (w_i, "worst", "tab:red")):
            score = (f"{a.rows[i]['score']:,} trials" if a.rows[i]["reached"]
                     else f"never reached 95% (≥ {a.cap:,})")
            ax.plot(a.x_trials, mean_learn[i], label=f"{which}: {score}", color=colour)
        ax.axhline(0.95, color="k", ls=":", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{c} ({a.eta(c, ' = ')})", fontsize=9)
        ax.legend(fontsize=7, loc="best")
        ax.xaxis.set_major_formatter(THOUSANDS)
    for ax in list(axes.flat)[len(a.conditions):]:
        ax.axis("off")
    for row in axes:
        row[0].set_ylabel("mean test success,\nlearnable tasks", fontsize=9)
    for ax in list(axes.flat)[max(0, len(a.conditions) - ncol):len(a.conditions)]:  # the lowest panel of each column
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("training trials")
    fig.suptitle("Best and worst replication of each condition at its best η"
                 + ("\n" if ncol < 3 else " ") + "(trials to 95%; dotted: 95%)", fontsize=11)
    save_figure(fig, fig_dir / "best_worst_replication.png", 110)


def figure_workspace(a: Analysis, fig_dir: Path) -> None:
    """The arm's workspace (models.md §3.1): the hand positions of every (α, β) in [0°, 180°]², the
    maximal reach, and the 8 objects numbered, learnable ones filled."""
    w = a.run.cfg.world
    q = np.stack(np.meshgrid(np.linspace(0, 180, 181), np.linspace(0, 180, 181)), axis=-1).reshape(-1, 2)
    hand = np.asarray(arm2d.hand_position(q))
    reach = 2 * arm2d.SEGMENT_LENGTH
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    ax.scatter(hand[:, 0], hand[:, 1], s=1, color="0.85", label="hand positions (α, β in 0-180°)", rasterized=True)
    ax.add_patch(plt.Circle((0, 0), reach, fill=False, ls="--", color="0.4", label=f"maximal reach ({reach:g})"))
    ax.plot(0, 0, "ks", label="shoulder")
    for t, (x, y) in enumerate(w.object_centres):
        learnable = t in w.learnable_tasks
        ax.add_patch(plt.Circle((x, y), w.object_radius, color="tab:blue" if learnable else "tab:red",
                                alpha=0.5 if learnable else 0.25, lw=1.5, ec="k"))
        ax.text(x, y, str(t), ha="center", va="center", fontsize=10, weight="bold")
    ax.scatter([], [], s=120, color="tab:blue", alpha=0.5, label="learnable object (task number)")
    ax.scatter([], [], s=120, color="tab:red", alpha=0.25, label="object out of reach")
    ax.set_aspect("equal")
    extent = max(reach, *(abs(v) + w.object_radius for c in w.object_centres for v in c)) + 0.5
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_xlabel("x (units)")
    ax.set_ylabel("y (units)")
    ax.set_title(f"Workspace and objects (radius {w.object_radius:g})")
    ax.legend(fontsize=8, loc="lower left", framealpha=0.9)
    save_figure(fig, fig_dir / "workspace.png", 120)


def figure_boxplot_reaching(a: Analysis, fig_dir: Path) -> None:
    """Box plots of the scores of the conditions that reach 95% (best η)."""
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(a.reaching)), 4.5))
    reached = [[a.rows[i]["reached"] for i in a.rows_of(c, a.best[c])] for c in a.reaching]
    score_boxplot(ax, [tick(c) for c in a.reaching], [a.groups[c] for c in a.reaching], a.cap, reached)
    score_axis(ax, a.cap)
    ax.set_ylabel("trials to 95% (every replication a point)")
    ax.set_title("Trials to 95% per replication, at each condition's best η\n"
                 "(the conditions where at least half the replications reach 95%)", fontsize=10)
    plt.setp(ax.get_xticklabels(), rotation=30, fontsize=8)
    save_figure(fig, fig_dir / "boxplot_reaching.png", 120)


def curve_groups(a: Analysis) -> dict[str, list[str]]:
    """The conditions of each curves figure: the PE family, the PEI family, TD and RND, and the user's signals."""
    groups = {f: [c for c in a.conditions if family_of(c) == f] for f in ("PE", "PEI", "user")}
    groups["TD_RND"] = [c for c in NO_PREDICTOR if c in a.conditions]
    return {name: cs for name, cs in groups.items() if cs}


def figure_curves_best_lr(a: Analysis, fig_dir: Path) -> None:
    """Per family (curves_best_lr_PE.png, …_PEI.png, …_TD_RND.png): each condition's test success on every
    learnable task and the frequency with which each is selected, at its best η, mean over replications;
    one legend for the figure."""
    metrics, learnable = a.run.metrics, list(a.run.cfg.world.learnable_tasks)
    impossible = [t for t in range(metrics["test_success"].shape[2]) if t not in learnable]
    sel_frac = selection_fractions(metrics["train_selections"])
    for name, cs in curve_groups(a).items():
        fig, axes = plt.subplots(len(cs), 2, figsize=(11, 2.3 * len(cs) + 1.0), squeeze=False, sharex=True)
        for (ax_s, ax_p), c in zip(axes, cs):
            idx = a.rows_of(c, a.best[c])
            for j, task in enumerate(learnable):
                kw = {"color": plt.cm.tab10(j), "label": f"task {task}"}
                ax_s.plot(a.x_trials, metrics["test_success"][idx][:, :, task].mean(axis=0), **kw)
                ax_p.plot(a.x_trials, sel_frac[idx][:, :, task].mean(axis=0), **kw)
            ax_p.plot(a.x_trials, sel_frac[idx][:, :, impossible].sum(axis=2).mean(axis=0), color="gray", ls="--",
                      label=f"the {len(impossible)} unreachable tasks (sum)")
            row_label = tick(c) if is_user_condition(c) else c  # a user signal's module on a line of its own
            ax_s.set_ylabel(f"{row_label}\n{a.eta(c, ' = ')}, n = {len(idx)}", fontsize=9)  # the column's title: the quantity
            ax_p.set_ylabel("selection frequency", fontsize=9)
            for ax in (ax_s, ax_p):
                ax.set_ylim(-0.02, 1.02)
                ax.xaxis.set_major_formatter(THOUSANDS)
                ax.tick_params(labelsize=8)
        axes[0, 0].set_title("test success per learnable task", fontsize=10)
        axes[0, 1].set_title(f"selection frequency per {a.run.cfg.protocol.trials_per_segment}-trial block", fontsize=10)
        for ax in axes[-1]:
            ax.set_xlabel("training trials")
        height = fig.get_figheight()  # title, then the shared legend, then the panels (offsets in inches)
        title = {**FAMILY_TITLES, "TD_RND": "TD and RND"}[name]
        at_best = "" if name == "TD_RND" else " at each condition's best η"
        fig.suptitle(f"{title}: learning and selection{at_best} (mean over replications)",
                     fontsize=11, y=1 - 0.08 / height, va="top")
        handles, labels = axes[0, 1].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.38 / height), ncol=len(labels),
                   fontsize=9, frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.75 / height))
        save_figure(fig, fig_dir / f"curves_best_lr_{name}.png", 110, tight=False)


def figure_td_condition(a: Analysis, fig_dir: Path) -> None:
    """The TD condition: test success, selection frequency and mean TD signal of every task."""
    metrics, learnable = a.run.metrics, list(a.run.cfg.world.learnable_tasks)
    sel_frac = selection_fractions(metrics["train_selections"])
    idx = a.rows_of("TD", NO_LR)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    for task in range(metrics["test_success"].shape[2]):
        style = {"ls": "-" if task in learnable else "--", "color": plt.cm.tab10(task % 10)}
        axes[0].plot(a.x_trials, metrics["test_success"][idx][:, :, task].mean(axis=0),
                     label=f"task {task}" + ("" if task in learnable else " (out of reach)"), **style)
        axes[1].plot(a.x_trials, sel_frac[idx][:, :, task].mean(axis=0), **style)
        axes[2].plot(a.x_trials, metrics["signal_mean"][idx][:, :, task].mean(axis=0), **style)
    axes[0].set_title("TD: test success")
    axes[1].set_title("TD: selection frequency")
    axes[2].set_title("TD: mean TD signal per trial")
    for ax, label in zip(axes, ("test success (mean over replications)", "share of the training selections",
                                "mean |TD error| signal per trial")):
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.set_xlabel("trials")
        ax.xaxis.set_major_formatter(THOUSANDS)
    save_figure(fig, fig_dir / "td_condition.png", 120)


def figure_ranking(a: Analysis, fig_dir: Path) -> None:
    """Every condition ranked by its mean score at its best η."""
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(a.ranking) + 1.5))
    ax.barh(range(len(a.ranking)), [a.summary[c]["mean_score"] for c in a.ranking],
            color=[ch4_user.USER_COLOUR if family_of(c) == "user" else ch4_user.OTHER_COLOUR for c in a.ranking])
    ax.set_yticks(range(len(a.ranking)))
    ax.set_yticklabels([f"{c} ({a.eta(c)})" for c in a.ranking], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("mean trials to 95% (cap dotted: never)")
    ax.axvline(a.cap, color="gray", ls=":")
    ax.xaxis.set_major_formatter(THOUSANDS)
    ax.set_title("Overall ranking (best η per condition)")
    save_figure(fig, fig_dir / "ranking.png", 120)


# -- report.md ------------------------------------------------------------------------------------


def beside_the_run(a: Analysis) -> dict:
    """What the report sets beside the run (report_with.toml, ch4_companions): the study-vs-imjax rows over
    this layout and the others, their notes, and the PEI-mode run's analysis and numbers."""
    layouts = study_table.by_layout(a, analyse)
    pei_runs = list(a.run.companions.get("pei_modes", {}).values())
    pei = analyse(pei_runs[0]) if pei_runs else None
    return {"comparison": study_table.compare(ch4_study.FINDINGS, layouts),
            "notes": {k: ch4_companions.layout_note(x, a) for k, x in layouts.items()},
            "pei_analysis": pei, "pei_modes": ch4_companions.pei_modes_numbers(pei) if pei else None,
            "user_ranking": ch4_user.ranking(a)}


def study_table_lines(beside: dict, smoke: bool = False) -> list[str]:
    head = ["## The study vs imjax" + (" (a smoke run: most findings need conditions and trials it does not have)"
                                      if smoke else ""), ""]
    return [*head,
            "One row per finding of the study (docs/study_results.md), measured as the study measures it: "
            "each condition's replications at every η pooled (TD and RND their own), tested within a family. "
            "\"Reaches 95%\" both ways: at least half of those replications do, and so does their mean curve. An "
            "ordering counts where it is in the study's direction and significant; \"like\" means no significant "
            "difference. The study gives no object positions, so "
            "verdicts are on orderings, reaching and tests; our trial counts stand beside them. How each "
            "verdict is decided: `imjax/analysis/ch4_study.py`; the rows are in stats.json, `study_vs_imjax`.", "",
            *study_table.markdown(beside["comparison"], beside["notes"])]


def pei_mode_text(a: Analysis) -> str:
    """The config's PEI mode, or the modes the conditions name (``PEI-TP:signed``) where they set their own."""
    modes = ch4_companions.pei_modes(a)
    if not modes or not any(family_of(c) == "PEI" for c in a.conditions):
        return f"`{a.run.cfg.predictor.pei_mode}`"
    return "per condition (" + ", ".join(f"`{m}`" for m in modes) + ")"


def markdown(a: Analysis, picks: dict[str, dict], beside: dict) -> list[str]:
    cfg, manifest, tps = a.run.cfg, a.run.manifest, a.run.cfg.protocol.trials_per_segment
    learnable = list(cfg.world.learnable_tasks)
    L = [f"# Chapter 4: which IM signal drives the learning of many skills ({manifest.get('experiment', 'ch4')})", "",
         f"{len(a.run.table)} replications, {a.cap:,} trials each, test every {tps} trials "
         f"({cfg.protocol.test_trials_per_task} test trials per task, learning off, noise on). "
         f"PEI mode: {pei_mode_text(a)}. Device: {device_text(manifest)}. {wall_time_text(manifest)} "
         f"{git_commit_text(manifest)}", ""]
    if a.cap < cfg.protocol.trials:
        L += [f"**Partial run: {a.cap:,} of {cfg.protocol.trials:,} trials per replication** "
              f"({a.cap // tps} of {cfg.protocol.trials // tps} segments); scores are capped at {a.cap:,}.", ""]
    smoke = cfg.protocol.trials < ch4_study.STUDY_TRIALS
    if smoke:  # a first look: what was learnt comes first, and the study table is named for what it is
        L += [f"**A smoke run**: {cfg.protocol.trials:,} trials per replication and {len(a.run.table):,} replications, "
              f"against the study's {ch4_study.STUDY_TRIALS:,} and {ch4_study.STUDY_REPLICATIONS:,}. It shows whether "
              "learning happens (the table just below); the study's findings need the study's scale, whose config is "
              f"`{ch4_study.STUDY_CONFIG}` (its committed run: results/ch4/ch4_full/).", ""]
        L += learning_lines(a)
    L += ["Score = first test at which the mean success over the learnable tasks "
          f"{learnable} is ≥ 95%; {a.cap:,} if never (final success reported). "
          + censoring_text(a.cap, "the rank tests (Kruskal-Wallis, Dunn, Mann-Whitney: ties at the cap)"), "",
          "![workspace](figures/workspace.png)", ""]
    if beside["user_ranking"]:
        L += ch4_user.markdown_lines(beside["user_ranking"])
    L += study_table_lines(beside, smoke)
    L += ["## Scores at the best learning rate of each condition", "",
          "| rank | condition | best η | n | mean score | sd | median | reached 95% | final success |",
          "|---|---|---|---|---|---|---|---|---|"]
    for i, c in enumerate(a.ranking, 1):
        s = a.summary[c]
        L.append(f"| {i} | {c} | {a.label(c)} | {s['n']} | {s['mean_score']:,.0f} | {s['sd_score']:,.0f} | "
                 f"{s['median_score']:,.0f} | {s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
    L += ["", "![ranking](figures/ranking.png)", "", "![by condition](figures/trials_to_95_by_condition.png)", ""]
    L += [] if smoke else learning_lines(a)
    if a.predictor_conditions:
        L += ["## Per learning rate (mean trials to 95% / fraction reaching)", "",
              "| condition | " + " | ".join(f"η={lr:g}" for lr in a.lrs) + " |", "|---|" + "---|" * len(a.lrs)]
        for c in a.predictor_conditions:
            cells = [("" if (c, j) not in a.per_lr else
                      f"{a.per_lr[(c, j)]['mean_score']:,.0f} / {a.per_lr[(c, j)]['reached_fraction']:.0%}")
                     for j in range(len(a.lrs))]
            L.append(f"| {c} | " + " | ".join(cells) + " |")
        L += ["", "![by lr](figures/trials_to_95_by_lr.png)", ""] if len(a.lrs) > 1 else [""]
    L += ["## Statistics", ""]
    if a.test.get("kruskal"):
        k = a.test["kruskal"]
        L += [f"Kruskal-Wallis over the {len(a.reaching)} conditions reaching 95% in at least half of their "
              f"replications (best η): {_kruskal_numbers(k)}.", "",
              "Dunn post-hoc, Bonferroni-adjusted p-values:", "",
              "| | " + " | ".join(a.reaching) + " |", "|---|" + "---|" * len(a.reaching)]
        for x in a.reaching:
            L.append(f"| {x} | " + " | ".join(f"{a.test['dunn_bonferroni'][x][y]:.3g}" for y in a.reaching) + " |")
        L += ["", "![box plots](figures/boxplot_reaching.png)", ""]
    else:
        L += [f"No Kruskal-Wallis test: {a.test.get('note')} (conditions reaching 95%: {a.reaching}).", ""]
    L += study_lines(a)
    if beside["pei_analysis"]:
        L += ch4_companions.pei_modes_lines(beside["pei_analysis"], beside["pei_modes"])
    L += ["## Best and worst replication per condition", "", "| condition | best (score, final) | worst (score, final) |",
          "|---|---|---|"]
    for c in a.conditions:
        b, w = a.rows[picks[c]["best"]], a.rows[picks[c]["worst"]]
        L.append(f"| {c} | {b['score']:,} ({b['final_success']:.2f}) | {w['score']:,} ({w['final_success']:.2f}) |")
    L += ["", "![best/worst](figures/best_worst_replication.png)", "",
          "## Learning and selection curves (best η)", ""]
    L += [f"![curves {name}](figures/curves_best_lr_{name}.png)" for name in curve_groups(a)] + [""]
    if "TD" in a.conditions:
        L += ["## TD condition", "", "![td](figures/td_condition.png)", ""]
    L += ["Numbers behind every figure: `scores.csv` (one row per replication) and `stats.json`."]
    return L


def _kruskal_numbers(k: dict) -> str:
    return f"H = {k['H']:.2f}, df = {k['df']}, p = {k['p']:.3g}"


def _kruskal_text(test: dict) -> str:
    k = test.get("kruskal")
    return f"Kruskal-Wallis {_kruskal_numbers(k)}" if k else f"no Kruskal-Wallis test: {test.get('note')}"


def study_lines(a: Analysis) -> list[str]:
    """The study's analysis (every η pooled, tested per family) and the held-out best η."""
    pooled, held = a.study["pooled_summary"], a.study["held_out"]
    k = held["chosen_on_reps_below"]
    L = ["## The study's analysis: every learning rate pooled", "",
         "Each condition's replications at all its learning rates together (TD and RND, without a learning "
         "rate, with their own replications), tested within each family with TD and RND as references.", "",
         "| condition | n | mean score | sd | median | reached 95% | final success |", "|---|---|---|---|---|---|---|"]
    for c in sorted(a.conditions, key=lambda c: (pooled[c]["mean_score"], -pooled[c]["mean_final_success"])):
        s = pooled[c]
        L.append(f"| {c} | {s['n']} | {s['mean_score']:,.0f} | {s['sd_score']:,.0f} | {s['median_score']:,.0f} | "
                 f"{s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
    L.append("")
    for family, test in a.study["pooled_family_tests"].items():
        L.append(f"- {family} family ({', '.join(test['groups'])}): {_kruskal_text(test)}.")
    L += ["", "Dunn's pairwise p-values (Bonferroni) within each family: `stats.json`, `studys_analysis`.", "",
          "![pooled by family](figures/study_pooled_by_family.png)", ""]
    if a.predictor_conditions and k > 0:
        L += [f"## Best η chosen on replication{f's 0-{k - 1}' if k > 1 else ' 0'}, scored on the others", "",
              "Choosing each condition's best η on the same replications that score it favours the conditions "
              "that have an η to choose; here the choice and the score use different replications (TD and RND, "
              "with nothing to choose, keep all theirs).", "",
              "| condition | η chosen | n scored | mean score | reached 95% | final success |", "|---|---|---|---|---|---|"]
        for c in a.conditions:
            if c in held["summary"]:
                s = held["summary"][c]
                L.append(f"| {c} | {lr_label(a.lrs, held['best_lr_index'][c])} | {s['n']} | {s['mean_score']:,.0f} | "
                         f"{s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
        L.append("")
    return L


def learning_lines(a: Analysis) -> list[str]:
    """What rose and by how much: success over the learnable tasks at the first and the last test."""
    every = a.rise["all"]
    first, last = int(a.x_trials[0]), int(a.x_trials[-1])
    L = [f"## What was learnt (best η): mean test success over the learnable tasks, first test ({first:,} trials) "
         f"and last ({last:,})", "", "| condition | first test | last test | rise | replications that rose |",
         "|---|---|---|---|---|"]
    for c in a.ranking:
        r = a.rise[c]
        L.append(f"| {c} | {r['mean_before']:.3f} | {r['mean_after']:.3f} | {r['mean_after'] - r['mean_before']:+.3f} | "
                 f"{r['rose']} of {r['n']} |")
    test = (f"one-sided Wilcoxon signed-rank test over all {every['n']} replications: W = "
            f"{every['wilcoxon']['statistic']:.1f}, p = {every['wilcoxon']['p']:.3g}" if every["wilcoxon"]
            else f"no test: {every['note']}")
    L += ["", f"Over all conditions success rose from {every['mean_before']:.3f} to {every['mean_after']:.3f} "
          f"({every['rose']} of {every['n']} replications rose, {every['fell']} fell; {test}).", ""]
    return L


def write_report(run: SavedRun) -> str:
    """Every output of a chapter-4 run directory; returns report.md's text."""
    run_dir, fig_dir = output_dirs(run)
    a = analyse(run)
    beside = beside_the_run(a)
    write_numbers(a, run_dir, beside)
    picks = best_and_worst(a)
    figure_trials_to_95_by_condition(a, fig_dir)
    if a.predictor_conditions and len(a.lrs) > 1:  # with one η the table says it all
        figure_trials_to_95_by_lr(a, fig_dir)
    figure_best_worst(a, fig_dir, picks)
    figure_workspace(a, fig_dir)
    if a.reaching:
        figure_boxplot_reaching(a, fig_dir)
    figure_curves_best_lr(a, fig_dir)
    if "TD" in a.conditions:
        figure_td_condition(a, fig_dir)
    figure_ranking(a, fig_dir)
    figure_study_pooled_by_family(a, fig_dir)
    if beside["pei_analysis"]:
        ch4_companions.figure_pei_modes(beside["pei_analysis"], fig_dir)
    if beside["user_ranking"]:
        ch4_user.figure(beside["user_ranking"], fig_dir)
    return write_markdown(run_dir, markdown(a, picks, beside))

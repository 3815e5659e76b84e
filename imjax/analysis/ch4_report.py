"""Chapter-4 outputs (SPEC.md §3.5): scores.csv, stats.json, figures/*.png and report.md."""

from __future__ import annotations

import csv
import io as _io
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from imjax.analysis.run_info import device_text, wall_time_text  # noqa: E402
from imjax.analysis.scores import reached_criterion, trials_covered, trials_to_criterion  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.experiments.ch4 import ALL_CONDITION_NAMES  # noqa: E402

# trial counts on curve axes in thousands (400,000 trials in full digits crowd a narrow panel)
_THOUSANDS = FuncFormatter(lambda x, _: f"{x / 1000:g}k" if x else "0")


def _lr_key(row) -> str:
    lr = row["lr"]
    return "-" if lr is None or (isinstance(lr, float) and math.isnan(lr)) else f"{lr:g}"


def score_table(cfg, metrics, table):
    """Per replication: condition, lr, rep, score (capped at the trials run), final success."""
    tps = cfg.protocol.trials_per_segment
    score, final = trials_to_criterion(metrics["test_success"], cfg.world.learnable_tasks, tps,
                                       trials_covered(metrics["test_success"], tps))
    return [{"condition": r["condition"], "lr": _lr_key(r), "rep": r["rep"], "score": int(s), "final_success": float(f)}
            for r, s, f in zip(table, score, final)]


def best_lrs(rows, conditions):
    """For each condition, the learning rate with the lowest mean score (ties: higher final success)."""
    best = {}
    for c in conditions:
        by_lr = {}
        for r in rows:
            if r["condition"] == c:
                by_lr.setdefault(r["lr"], []).append(r)
        best[c] = min(by_lr, key=lambda lr: (np.mean([x["score"] for x in by_lr[lr]]),
                                             -np.mean([x["final_success"] for x in by_lr[lr]])))
    return best


def _summary(rs, cap):
    s = np.array([r["score"] for r in rs])
    f = np.array([r["final_success"] for r in rs])
    return {"n": len(rs), "mean_score": float(s.mean()), "sd_score": float(s.std(ddof=1)) if len(s) > 1 else 0.0,
            "median_score": float(np.median(s)), "reached_fraction": float(np.mean(reached_criterion(s, f, cap))),
            "mean_final_success": float(f.mean())}


def _curve_index(table, cond, lr):
    return [i for i, r in enumerate(table) if r["condition"] == cond and _lr_key(r) == lr]


def write_report(run_dir: Path, cfg, metrics: dict, table: list[dict], manifest: dict) -> str:
    run_dir = Path(run_dir)
    fig_dir = run_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    cap = trials_covered(metrics["test_success"], cfg.protocol.trials_per_segment)
    tps = cfg.protocol.trials_per_segment
    rows = score_table(cfg, metrics, table)
    conditions = [c for c in ALL_CONDITION_NAMES if any(r["condition"] == c for r in rows)]
    best = best_lrs(rows, conditions)
    summary = {c: _summary([r for r in rows if r["condition"] == c and r["lr"] == best[c]], cap) for c in conditions}
    per_lr = {}
    for r in rows:
        per_lr.setdefault((r["condition"], r["lr"]), []).append(r)
    per_lr_summary = {f"{c}|{lr}": _summary(v, cap) for (c, lr), v in per_lr.items()}

    buf = _io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["condition", "lr", "rep", "score", "final_success"])
    w.writeheader()
    w.writerows(rows)
    io.write_text(run_dir / "scores.csv", buf.getvalue())

    reaching = [c for c in conditions if summary[c]["reached_fraction"] >= 0.5]
    groups = {c: np.array([r["score"] for r in rows if r["condition"] == c and r["lr"] == best[c]]) for c in reaching}
    test = kruskal_dunn(groups)
    stats = {"criterion": "first test with mean success over the learnable tasks >= 0.95",
             "cap": cap, "best_lr": best, "summary_best_lr": summary, "summary_per_lr": per_lr_summary,
             "conditions_reaching_95": reaching, "kruskal_wallis_dunn": test,
             "pei_mode": cfg.predictor.pei_mode}
    io.write_json(run_dir / "stats.json", stats)

    x_trials = (np.arange(metrics["test_success"].shape[1]) + 1) * tps
    learnable = list(cfg.world.learnable_tasks)

    # 1. mean trials to 95% per condition (best lr), PE and PEI panels (+ TD, RND)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    for ax, sig in zip(axes, ("PE", "PEI")):
        cs = [c for c in conditions if c.startswith(sig + "-")] + [c for c in ("TD", "RND") if c in conditions]
        means = [summary[c]["mean_score"] for c in cs]
        sds = [summary[c]["sd_score"] for c in cs]
        bars = ax.bar(range(len(cs)), means, yerr=sds, capsize=3, color="tab:blue")
        for b, c in zip(bars, cs):
            if summary[c]["reached_fraction"] < 1.0:
                ax.text(b.get_x() + b.get_width() / 2, 0.97 * b.get_height(), f"final {summary[c]['mean_final_success']:.0%}",
                        ha="center", va="top", fontsize=7, rotation=90, color="white")
        ax.set_xticks(range(len(cs)))
        ax.set_xticklabels([f"{c}\n(η={best[c]})" for c in cs], fontsize=7)
        ax.set_title(f"{sig} signals: mean trials to 95% (best η)")
        ax.axhline(cap, color="gray", ls=":")
        ax.set_ylim(0, 1.1 * cap)
    axes[0].set_ylabel("trials")
    fig.tight_layout()
    fig.savefig(fig_dir / "trials_to_95_by_condition.png", dpi=120)
    plt.close(fig)

    # 2. the same per learning rate
    pred_conds = [c for c in conditions if c not in ("TD", "RND")]
    if pred_conds:
        lrs = [f"{lr:g}" for lr in cfg.predictor.lrs]
        fig, ax = plt.subplots(figsize=(14, 5))
        width = 0.8 / max(len(lrs), 1)
        for j, lr in enumerate(lrs):
            vals = [per_lr_summary.get(f"{c}|{lr}", {"mean_score": np.nan})["mean_score"] for c in pred_conds]
            ax.bar(np.arange(len(pred_conds)) + j * width, vals, width, label=f"η={lr}",
                   color=plt.cm.viridis(j / max(len(lrs) - 1, 1)))
        ax.set_xticks(np.arange(len(pred_conds)) + 0.4 - width / 2)
        ax.set_xticklabels(pred_conds, fontsize=8)
        ax.set_ylabel("mean trials to 95%")
        ax.axhline(cap, color="gray", ls=":")
        ax.legend(fontsize=7, ncol=3)
        ax.set_title("Trials to 95% per predictor learning rate")
        fig.tight_layout()
        fig.savefig(fig_dir / "trials_to_95_by_lr.png", dpi=120)
        plt.close(fig)

    # 3. best and worst replication per condition, 4. box plots, 5. curves of the best lr
    mean_learn = metrics["test_success"][:, :, learnable].mean(axis=2)
    ncol = 4
    nrow = math.ceil(len(conditions) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(16, 3 * nrow), squeeze=False)
    best_worst = {}
    for ax, c in zip(axes.flat, conditions):
        idx = _curve_index(table, c, best[c])
        sc = np.array([rows[i]["score"] for i in idx])
        fs = np.array([rows[i]["final_success"] for i in idx])
        order = np.lexsort((-fs, sc))
        b_i, w_i = idx[order[0]], idx[order[-1]]
        best_worst[c] = {"best": rows[b_i], "worst": rows[w_i]}
        ax.plot(x_trials, mean_learn[b_i], label=f"best ({rows[b_i]['score']:,})", color="tab:green")
        ax.plot(x_trials, mean_learn[w_i], label=f"worst ({rows[w_i]['score']:,})", color="tab:red")
        ax.axhline(0.95, color="k", ls=":", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{c} (η={best[c]})", fontsize=9)
        ax.legend(fontsize=7)
        ax.xaxis.set_major_formatter(_THOUSANDS)
    for ax in list(axes.flat)[len(conditions):]:
        ax.axis("off")
    fig.supxlabel("trials")
    fig.supylabel("mean test success, learnable tasks")
    fig.tight_layout()
    fig.savefig(fig_dir / "best_worst_replication.png", dpi=110)
    plt.close(fig)

    if reaching:
        fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(reaching)), 4.5))
        ax.boxplot([groups[c] for c in reaching], tick_labels=reaching)
        ax.set_ylabel("trials to 95%")
        ax.set_title("Conditions that reach 95% (best η)")
        plt.setp(ax.get_xticklabels(), rotation=30, fontsize=8)
        fig.tight_layout()
        fig.savefig(fig_dir / "boxplot_reaching.png", dpi=120)
        plt.close(fig)

    sel = metrics["train_selections"].astype(float)
    sel_frac = sel / np.maximum(sel.sum(axis=2, keepdims=True), 1)
    fig, axes = plt.subplots(len(conditions), 2, figsize=(12, 2.4 * len(conditions)), squeeze=False)
    for (ax_s, ax_p), c in zip(axes, conditions):
        idx = _curve_index(table, c, best[c])
        for j, task in enumerate(learnable):
            color = plt.cm.tab10(j)
            ax_s.plot(x_trials, metrics["test_success"][idx][:, :, task].mean(axis=0), color=color, label=f"task {task}")
            ax_p.plot(x_trials, sel_frac[idx][:, :, task].mean(axis=0), color=color)
        ax_p.plot(x_trials, sel_frac[idx][:, :, [t for t in range(8) if t not in learnable]].sum(axis=2).mean(axis=0),
                  color="gray", ls="--", label="impossible (sum)")
        ax_s.set_ylabel(c, fontsize=8)
        ax_s.set_ylim(-0.02, 1.02)
        ax_p.set_ylim(-0.02, 1.02)
        for ax in (ax_s, ax_p):
            ax.xaxis.set_major_formatter(_THOUSANDS)
    axes[0, 0].set_title("test success per learnable task (best η, mean over replications)")
    axes[0, 1].set_title("selection frequency per 500-trial block")
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    fig.supxlabel("trials")
    fig.tight_layout()
    fig.savefig(fig_dir / "curves_best_lr.png", dpi=100)
    plt.close(fig)

    # 6. TD condition curves
    if "TD" in conditions:
        idx = _curve_index(table, "TD", "-")
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        for task in range(8):
            ls = "-" if task in learnable else "--"
            axes[0].plot(x_trials, metrics["test_success"][idx][:, :, task].mean(axis=0), ls=ls, label=f"task {task}")
            axes[1].plot(x_trials, sel_frac[idx][:, :, task].mean(axis=0), ls=ls)
            axes[2].plot(x_trials, metrics["signal_mean"][idx][:, :, task].mean(axis=0), ls=ls)
        axes[0].set_title("TD: test success")
        axes[1].set_title("TD: selection frequency")
        axes[2].set_title("TD: mean TD signal per trial")
        axes[0].legend(fontsize=7, ncol=2)
        for ax in axes:
            ax.set_xlabel("trials")
            ax.xaxis.set_major_formatter(_THOUSANDS)
        fig.tight_layout()
        fig.savefig(fig_dir / "td_condition.png", dpi=120)
        plt.close(fig)

    # 7. overall ranking
    ranking = sorted(conditions, key=lambda c: (summary[c]["mean_score"], -summary[c]["mean_final_success"]))
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(ranking) + 1.5))
    ax.barh(range(len(ranking)), [summary[c]["mean_score"] for c in ranking], color="tab:purple")
    ax.set_yticks(range(len(ranking)))
    ax.set_yticklabels([f"{c} (η={best[c]})" for c in ranking], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("mean trials to 95% (cap = never)")
    ax.axvline(cap, color="gray", ls=":")
    ax.set_title("Overall ranking (best η per condition)")
    fig.tight_layout()
    fig.savefig(fig_dir / "ranking.png", dpi=120)
    plt.close(fig)

    # report.md
    L = [f"# Chapter 4: which IM signal drives the learning of many skills ({manifest.get('experiment', 'ch4')})", "",
         f"{len(table)} replications, {cap:,} trials each, test every {tps} trials "
         f"({cfg.protocol.test_trials_per_task} test trials per task, learning off, noise on). "
         f"PEI mode: `{cfg.predictor.pei_mode}`. Device: {device_text(manifest)}. {wall_time_text(manifest)} "
         f"Git commit {manifest.get('git_commit')}.", ""]
    if cap < cfg.protocol.trials:
        L += [f"**Partial run: {cap:,} of {cfg.protocol.trials:,} trials per replication** "
              f"({cap // tps} of {cfg.protocol.trials // tps} segments); scores are capped at {cap:,}.", ""]
    L += ["Score = first test at which the mean success over the learnable tasks "
         f"{learnable} is ≥ 95%; {cap:,} if never (final success reported).", "",
         "## Scores at the best learning rate of each condition", "",
         "| rank | condition | best η | n | mean score | sd | median | reached 95% | final success |",
         "|---|---|---|---|---|---|---|---|---|"]
    for i, c in enumerate(ranking, 1):
        s = summary[c]
        L.append(f"| {i} | {c} | {best[c]} | {s['n']} | {s['mean_score']:,.0f} | {s['sd_score']:,.0f} | "
                 f"{s['median_score']:,.0f} | {s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
    L += ["", "![ranking](figures/ranking.png)", "", "![by condition](figures/trials_to_95_by_condition.png)", ""]
    if pred_conds:
        L += ["## Per learning rate (mean trials to 95% / fraction reaching)", "",
              "| condition | " + " | ".join(f"η={lr:g}" for lr in cfg.predictor.lrs) + " |",
              "|---|" + "---|" * len(cfg.predictor.lrs)]
        for c in pred_conds:
            cells = []
            for lr in cfg.predictor.lrs:
                s = per_lr_summary.get(f"{c}|{lr:g}")
                cells.append("" if s is None else f"{s['mean_score']:,.0f} / {s['reached_fraction']:.0%}")
            L.append(f"| {c} | " + " | ".join(cells) + " |")
        L += ["", "![by lr](figures/trials_to_95_by_lr.png)", ""]
    L += ["## Statistics", ""]
    if test.get("kruskal"):
        k = test["kruskal"]
        L += [f"Kruskal-Wallis over the {len(reaching)} conditions reaching 95% in at least half of their "
              f"replications (best η): H = {k['H']:.2f}, df = {k['df']}, p = {k['p']:.3g}.", "",
              "Dunn post-hoc, Bonferroni-adjusted p-values:", "",
              "| | " + " | ".join(reaching) + " |", "|---|" + "---|" * len(reaching)]
        for a in reaching:
            L.append(f"| {a} | " + " | ".join(f"{test['dunn_bonferroni'][a][b]:.3g}" for b in reaching) + " |")
        L += ["", "![box plots](figures/boxplot_reaching.png)", ""]
    else:
        L += [f"No Kruskal-Wallis test: {test.get('note')} (conditions reaching 95%: {reaching}).", ""]
    L += ["## Best and worst replication per condition", "", "| condition | best (score, final) | worst (score, final) |",
          "|---|---|---|"]
    for c in conditions:
        b, wst = best_worst[c]["best"], best_worst[c]["worst"]
        L.append(f"| {c} | {b['score']:,} ({b['final_success']:.2f}) | {wst['score']:,} ({wst['final_success']:.2f}) |")
    L += ["", "![best/worst](figures/best_worst_replication.png)", "",
          "## Learning and selection curves (best η)", "", "![curves](figures/curves_best_lr.png)", ""]
    if "TD" in conditions:
        L += ["## TD condition", "", "![td](figures/td_condition.png)", ""]
    L += ["Numbers behind every figure: `scores.csv` (one row per replication) and `stats.json`."]
    text = "\n".join(L) + "\n"
    io.write_text(run_dir / "report.md", text)
    return text

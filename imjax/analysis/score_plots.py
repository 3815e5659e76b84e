"""Plot pieces the chapters' figures share: bars of mean trials to 95% ± SD with the final success at the
foot of a bar that not every replication got to the top of, the capped score axis, thousands on an axis,
box plots of scores with every replication shown, and per-goal test-success bands."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

# trial counts on axes in thousands (400,000 trials in full digits crowd a narrow panel)
THOUSANDS = FuncFormatter(lambda x, _: f"{x / 1000:g}k" if x else "0")
# what score_bars prints at a bar's foot, for the figures' axis labels
FINAL_NOTE = "final success printed where not every replication reached 95%"
# a score that never reached the criterion counts at the cap: a bar of a mean holding one is hatched (the mean
# is a lower bound), a box plot's point of one is hollow (the replication's score is ≥ the cap)
CENSORED_HATCH = "///"
CENSORED_BAR = "hatched: some never reached 95%\n(counted at the cap: a lower bound)"
CENSORED_POINT = "never reached 95% (≥ cap)"


def score_bars(ax, cs: list[str], summary: dict[str, dict], cap: int, x=None, width: float = 0.8, **bar_kw) -> None:
    """Bars of the conditions' mean score ± SD at x (default 0, 1, …), the final success at the foot of
    each bar where not every replication reached 95% (clear of the error bar); then the capped axis."""
    x = np.arange(len(cs)) if x is None else np.asarray(x)
    bars = ax.bar(x, [summary[c]["mean_score"] for c in cs], width, yerr=[summary[c]["sd_score"] for c in cs],
                  capsize=3, ecolor="0.3", **{"color": "tab:blue", **bar_kw})
    censored = False
    for b, c in zip(bars, cs):
        if summary[c]["reached_fraction"] < 1.0:  # a mean with censored scores in it: a lower bound, hatched
            censored = True
            b.set_hatch(CENSORED_HATCH)
            b.set_edgecolor("white")
            ax.text(b.get_x() + b.get_width() / 2, 0.04 * cap, f"final {summary[c]['mean_final_success']:.0%}",
                    ha="center", va="bottom", fontsize=7, rotation=90, color="white")
    score_axis(ax, cap)
    if censored:
        ax.bar([np.nan], [np.nan], color="tab:blue", hatch=CENSORED_HATCH, edgecolor="white", label=CENSORED_BAR)
        ax.legend(fontsize=7, loc="upper left")
    legend_room(ax, summary, cap)


def legend_room(ax, summary: dict[str, dict], cap: int) -> None:
    """Where some bar holds censored scores (score_bars' legend), the axis up to 1.32 × the cap: the legend
    sits above the cap, clear of the bars and their error bars (call it last on axes that share y)."""
    if any(v["reached_fraction"] < 1.0 for v in summary.values()):
        ax.set_ylim(0, 1.32 * cap)


def censored_counts(ax, positions, reached: list[np.ndarray], cap: int) -> None:
    """Above each box whose group holds replications that never reached the criterion: a hollow marker at
    the cap and their count ("k ≥ cap"), so that a box drawn to the cap is not read as measured there."""
    for x, ok in zip(positions, reached):
        k = int(np.sum(~np.asarray(ok, bool)))
        if k:
            ax.scatter([x], [cap], s=22, facecolors="none", edgecolors="0.2", zorder=4)
            ax.text(x, 1.03 * cap, f"{k} ≥ cap", ha="center", va="bottom", fontsize=6.5, color="0.2")


def score_axis(ax, cap: int) -> None:
    """The score axis: 0 to a little above the cap (dotted), in thousands."""
    ax.axhline(cap, color="gray", ls=":")
    ax.set_ylim(0, 1.1 * cap)
    ax.yaxis.set_major_formatter(THOUSANDS)


def score_boxplot(ax, names: list[str], samples: list[np.ndarray], cap: int, reached: list[np.ndarray] | None = None) -> None:
    """Box plots of each group's scores with every replication's score jittered sideways: filled where it
    reached the criterion, hollow where it never did (reached, per group; None: a score at the cap counts as
    never), with the cap dotted and a legend entry for the hollow points."""
    ax.boxplot(samples, tick_labels=names, showfliers=False)
    jitter = np.random.default_rng(0)
    any_censored = False
    for k, x in enumerate(samples):
        x = np.asarray(x)
        ok = np.asarray(reached[k], bool) if reached is not None else x < cap
        at = k + 1 + jitter.uniform(-0.12, 0.12, len(x))
        colour = f"C{k % 10}"
        ax.scatter(at[ok], x[ok], s=10, alpha=0.6, zorder=3, color=colour)
        if (~ok).any():
            any_censored = True
            ax.scatter(at[~ok], x[~ok], s=18, zorder=3, facecolors="none", edgecolors=colour, lw=1.0)
    if any_censored:
        ax.axhline(cap, color="gray", ls=":")
        ax.scatter([], [], s=18, facecolors="none", edgecolors="0.3", label=CENSORED_POINT)
        ax.legend(fontsize=7, loc="lower right")
    ax.set_ylim(0, None)


def success_bands(ax, x: np.ndarray, success: np.ndarray, labels: list[str], mean_label: str,
                  mean_over=None) -> None:
    """success [reps, tests, goals]: each goal's median over replications (interquartile range shaded),
    the mean over replications and the goals `mean_over` (None: all; the score's goals) in black, the 95%
    criterion dotted."""
    import matplotlib.pyplot as plt

    for g, label in enumerate(labels):
        q25, q50, q75 = np.percentile(success[:, :, g], [25, 50, 75], axis=0)
        ax.plot(x, q50, color=plt.cm.tab10(g), label=label)
        ax.fill_between(x, q25, q75, color=plt.cm.tab10(g), alpha=0.15, lw=0)
    scored = success if mean_over is None else success[:, :, list(mean_over)]
    ax.plot(x, scored.mean(axis=(0, 2)), color="k", lw=2, label=mean_label)
    ax.axhline(0.95, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("training trials")
    ax.set_ylim(-0.02, 1.02)

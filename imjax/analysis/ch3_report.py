"""Chapter-3 outputs (models.md §2.4): final measures per set-up, condition and Re, Kruskal-Wallis with Dunn
across the conditions, the learning curves, report.md.

A replication's final value of a measure is its mean over the last FINAL_TESTS tests [D] (one test is
50 trials: a single one is noisy). The measures are systems/dopamine.TEST_MEASURES (fractions of test
trials or steps) and, per training segment, the event reinforcements per step (REWARD_EVENTS).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis.run_info import device_text, output_dirs, save_figure, wall_time_text, write_markdown  # noqa: E402
from imjax.analysis.score_plots import THOUSANDS  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402
from imjax.systems.dopamine import REWARD_EVENTS, TEST_MEASURES  # noqa: E402

FINAL_TESTS = 10  # [D] tests averaged for a replication's final value


class Analysis(NamedTuple):
    run: SavedRun
    x_trials: np.ndarray  # trials at each test
    cells: dict[tuple, list[int]]  # (setup, condition, Re) -> table rows
    final: dict[tuple, dict]  # cell -> measure -> [replications] final values
    tests: dict[tuple, dict]  # (setup, Re) -> kruskal_dunn of the final eaten fraction across conditions


def analyse(run: SavedRun) -> Analysis:
    ts = run.metrics["test_success"]  # [rows, tests, measures]
    k = min(FINAL_TESTS, ts.shape[1])
    cells: dict[tuple, list[int]] = {}
    for i, r in enumerate(run.table):
        cells.setdefault((r["setup"], r["condition"], r["reward_eat"]), []).append(i)
    final = {c: {m: ts[idx, -k:, j].mean(axis=1) for j, m in enumerate(TEST_MEASURES)} for c, idx in cells.items()}
    tests = {}
    for setup, re in dict.fromkeys((c[0], c[2]) for c in cells):
        groups = {c[1]: final[c]["eaten"] for c in cells if c[0] == setup and c[2] == re}
        tests[(setup, re)] = kruskal_dunn(groups)
    x = (np.arange(ts.shape[1]) + 1) * run.cfg.protocol.trials_per_segment
    return Analysis(run, x, cells, final, tests)


def _label(cell) -> str:
    return f"set-up {cell[0]}, {cell[1]}, Re {cell[2]:g}"


def write_numbers(a: Analysis, run_dir: Path) -> None:
    rows = [{"setup": r["setup"], "condition": r["condition"], "reward_eat": r["reward_eat"], "rep": r["rep"],
             **{f"final_{m}": float(a.final[c][m][n]) for m in TEST_MEASURES}}
            for c, idx in a.cells.items() for n, r in enumerate(a.run.table[i] for i in idx)]
    io.write_csv(run_dir / "scores.csv", rows)
    io.write_json(run_dir / "stats.json", {
        "final": f"mean of the last {FINAL_TESTS} tests", "measures": list(TEST_MEASURES),
        "summary": {_label(c): {m: {"mean": float(v.mean()), "median": float(np.median(v))} for m, v in f.items()}
                    for c, f in a.final.items()},
        "kruskal_wallis_dunn_eaten": {f"set-up {s}, Re {re:g}": t for (s, re), t in a.tests.items()}})


def figure_curves(a: Analysis, fig_dir: Path) -> None:
    """Per set-up and Re: % eaten, % of steps foveating the food, touching, grasping, and Rf, Rt per step vs
    trials, a line per condition (median over replications, interquartile range shaded)."""
    ts, rew = a.run.metrics["test_success"], a.run.metrics["reward_events_per_step"]
    panels = [("eaten", "eaten (fraction of test trials)"), ("look_steps", "food in the fovea (of test steps)"),
              ("touch_steps", "touching (of test steps)"), ("grasp_steps", "grasp on (of test steps)")]
    keys = list(dict.fromkeys((c[0], c[2]) for c in a.cells))
    fig, axes = plt.subplots(len(keys), len(panels) + 2, figsize=(3.6 * (len(panels) + 2), 3.0 * len(keys) + 0.8),
                             squeeze=False, sharex=True)
    for row, (setup, re) in zip(axes, keys):
        for cell in (c for c in a.cells if c[0] == setup and c[2] == re):
            idx, colour = a.cells[cell], plt.cm.tab10(["intrinsic", "extrinsic", "subtasks"].index(cell[1]))
            series = [ts[idx, :, TEST_MEASURES.index(m)] for m, _ in panels]
            series += [rew[idx, :, REWARD_EVENTS.index("Rf")], rew[idx, :, REWARD_EVENTS.index("Rt")]]
            for ax, y in zip(row, series):
                q25, q50, q75 = np.percentile(y, [25, 50, 75], axis=0)
                ax.plot(a.x_trials, q50, color=colour, label=cell[1])
                ax.fill_between(a.x_trials, q25, q75, color=colour, alpha=0.15, lw=0)
        for j, (ax, title) in enumerate(zip(row, [t for _, t in panels] + ["Rf received per step (training)",
                                                                           "Rt received per step (training)"])):
            ax.set_title(f"set-up {setup}, Re {re:g}: {title}", fontsize=8)
            if j < len(panels):
                ax.set_ylim(-0.02, 1.02)
            ax.xaxis.set_major_formatter(THOUSANDS)
    for ax in axes[-1]:
        ax.set_xlabel("training trials")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Chapter 3: learning curves per condition (median over replications, IQR shaded)")
    save_figure(fig, fig_dir / "curves.png", 100)


def figure_final_eaten(a: Analysis, fig_dir: Path) -> None:
    """Box plots of the final % eaten per condition, a panel per set-up and Re."""
    keys = list(dict.fromkeys((c[0], c[2]) for c in a.cells))
    fig, axes = plt.subplots(1, len(keys), figsize=(4.0 * len(keys) + 0.5, 4.0), squeeze=False, sharey=True)
    for ax, (setup, re) in zip(axes[0], keys):
        cells = [c for c in a.cells if c[0] == setup and c[2] == re]
        ax.boxplot([a.final[c]["eaten"] for c in cells], tick_labels=[c[1] for c in cells])
        k = a.tests[(setup, re)].get("kruskal")
        ax.set_title(f"set-up {setup}, Re {re:g}" + (f"\nKruskal-Wallis p = {k['p']:.2g}" if k else ""), fontsize=9)
        ax.set_ylim(-0.02, 1.02)
    axes[0, 0].set_ylabel(f"eaten (fraction of test trials, last {FINAL_TESTS} tests)")
    save_figure(fig, fig_dir / "final_eaten.png", 110)


def write_report(run: SavedRun) -> str:
    run_dir, fig_dir = output_dirs(run)
    a = analyse(run)
    write_numbers(a, run_dir)
    figure_curves(a, fig_dir)
    figure_final_eaten(a, fig_dir)
    cfg, manifest = run.cfg, run.manifest
    L = ["# Chapter 3: the dopamine model (eye and arm learn to foveate, touch, grasp and eat)", "",
         f"{len(run.table)} replications, {int(a.x_trials[-1]):,} trials each (of {cfg.protocol.trials:,}), a test of "
         f"{cfg.protocol.test_trials} trials every {cfg.protocol.trials_per_segment}. Device: {device_text(manifest)}. "
         f"{wall_time_text(manifest)} Git commit {manifest.get('git_commit')}.", "",
         f"## Final measures (mean over replications of each one's mean over its last "
         f"{min(FINAL_TESTS, len(a.x_trials))} tests)", "",
         "| set-up | condition | Re | n | " + " | ".join(TEST_MEASURES) + " |",
         "|---|---|---|---|" + "---|" * len(TEST_MEASURES)]
    for c, f in a.final.items():
        cells = " | ".join(f"{f[m].mean():.3f}" for m in TEST_MEASURES)
        L.append(f"| {c[0]} | {c[1]} | {c[2]:g} | {len(a.cells[c])} | {cells} |")
    L += ["", "## Kruskal-Wallis across the conditions (final eaten fraction)", ""]
    for (s, re), t in a.tests.items():
        k = t.get("kruskal")
        L.append(f"- set-up {s}, Re {re:g}: " + (f"H = {k['H']:.2f}, p = {k['p']:.3g}" if k else f"no test ({t.get('note')})"))
    L += ["", "![curves](figures/curves.png)", "", "![final eaten](figures/final_eaten.png)", "",
          "Numbers behind every figure: `scores.csv` and `stats.json`."]
    return write_markdown(run_dir, L)

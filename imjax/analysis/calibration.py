"""Outputs of the chapter-4 calibration: table, figure, layout suggestion, report."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis.run_info import save_figure  # noqa: E402
from imjax.analysis.scores import trials_to_threshold  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402


def candidates_of(table: list[dict]) -> list[tuple[float, float]]:
    """The candidate centres (x, y) in candidate order, from the replication table."""
    by_index = {r["candidate"]: (r["x"], r["y"]) for r in table}
    return [by_index[i] for i in sorted(by_index)]


def summarise(cfg, cands, successes: np.ndarray) -> list[dict]:
    """successes [rows, blocks] -> one dict per candidate with trials-to-95% statistics."""
    tt = trials_to_threshold(successes, cfg.block_trials, cfg.threshold, cfg.max_trials)
    out = []
    r = cfg.replications
    for i, (x, y) in enumerate(cands):
        v = tt[i * r:(i + 1) * r]
        final = successes[i * r:(i + 1) * r, -1] / cfg.block_trials
        out.append({"candidate": i, "x": x, "y": y, "median_trials": float(np.median(v)),
                    "min_trials": int(v.min()), "max_trials": int(v.max()),
                    "reached_fraction": float(np.mean(v < cfg.max_trials) if cfg.max_trials else 0),
                    "final_success": float(final.mean())})
    return out


def suggest_layout(rows: list[dict], easy_max=2000, difficult_min=20000, difficult_max=100000):
    """Two easy (median replication < easy_max) and two difficult (every replication in
    (difficult_min, difficult_max)) candidates, far enough apart not to overlap (> 2.5 units): the rule
    of models.md §3.1, easiest first and difficult ones nearest 40,000 trials first."""
    def pick(pool, n, taken):
        chosen = []
        for r in pool:
            if all(np.hypot(r["x"] - t["x"], r["y"] - t["y"]) > 2.5 for t in taken + chosen):
                chosen.append(r)
            if len(chosen) == n:
                break
        return chosen
    easy = pick(sorted([r for r in rows if r["median_trials"] < easy_max], key=lambda r: r["median_trials"]), 2, [])
    hard_pool = [r for r in rows if r["min_trials"] > difficult_min and r["max_trials"] < difficult_max]
    hard_pool.sort(key=lambda r: abs(r["median_trials"] - 40000))
    hard = pick(hard_pool, 2, easy)
    return easy, hard


def layout_centres(layout: dict, unreachable) -> list[list[float]]:
    """The 8 chapter-4 object centres of a calibration's layout.json: its 2 easy and 2 difficult objects
    (tasks 0-1, 2-3), then the given 4 unreachable ones (tasks 4-7)."""
    chosen = layout["easy"] + layout["difficult"]
    if len(chosen) != 4:
        raise ValueError(f"the calibration chose {len(layout['easy'])} easy and {len(layout['difficult'])} "
                         "difficult objects; a chapter-4 layout needs 2 of each")
    return [[c["x"], c["y"]] for c in chosen] + [list(c) for c in unreachable]


def write_report(run: SavedRun) -> str:
    """calibration.csv, layout.json, figures/calibration.png and report.md of a calibration run."""
    out_dir, cfg = Path(run.run_dir), run.cfg
    successes = run.metrics["train_successes"][..., 0]
    rows = summarise(cfg, candidates_of(run.table), successes)
    io.write_csv(out_dir / "calibration.csv", rows)
    easy, hard = suggest_layout(rows)
    io.write_json(out_dir / "layout.json", {"easy": easy, "difficult": hard, "radius": cfg.radius})

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    ax = axes[0]
    xs = np.array([r["x"] for r in rows])
    ys = np.array([r["y"] for r in rows])
    med = np.array([r["median_trials"] for r in rows])
    sc = ax.scatter(xs, ys, c=np.log10(med), cmap="viridis", s=120, edgecolors="k")
    for r in easy + hard:
        ax.add_patch(plt.Circle((r["x"], r["y"]), cfg.radius, fill=False, color="red", lw=2))
    ax.add_patch(plt.Circle((0, 0), 8, fill=False, ls="--", color="gray"))
    ax.set_aspect("equal")
    ax.set_xlim(-9, 9)
    ax.set_ylim(-9, 9)
    ax.set_xlabel("x (units)")
    ax.set_ylabel("y (units)")
    ax.set_title(f"Median trials to {cfg.threshold:.0%} (log10), radius {cfg.radius}; red: chosen")
    fig.colorbar(sc, ax=ax, label="log10 trials")
    ax = axes[1]
    r = cfg.replications
    blocks = np.arange(1, successes.shape[1] + 1) * cfg.block_trials
    for sel, color in ((easy, "tab:green"), (hard, "tab:orange")):
        for c in sel:
            i = c["candidate"]
            mean = successes[i * r:(i + 1) * r].mean(axis=0) / cfg.block_trials
            ax.plot(blocks, mean, color=color, label=f"({c['x']:.1f}, {c['y']:.1f})")
    ax.axhline(cfg.threshold, color="k", ls=":")
    ax.set_xscale("log")
    ax.set_xlabel("training trials")
    ax.set_ylabel(f"success per block of {cfg.block_trials}")
    ax.set_title("Chosen easy (green) and difficult (orange) objects")
    ax.legend(fontsize=8)
    save_figure(fig, out_dir / "figures" / "calibration.png")

    lines = [f"# Chapter-4 calibration (radius {cfg.radius}, {cfg.replications} replications per candidate)", "",
             f"Single expert per candidate object, training success in blocks of {cfg.block_trials} trials; "
             f"score = trials at the first block with success ≥ {cfg.threshold:.0%} "
             f"({cfg.max_trials:,} if never).", "", "![calibration](figures/calibration.png)", "",
             "| x | y | median | min | max | final success |", "|---|---|---|---|---|---|"]
    for row in sorted(rows, key=lambda q: q["median_trials"]):
        lines.append(f"| {row['x']:.2f} | {row['y']:.2f} | {row['median_trials']:,.0f} | {row['min_trials']:,} | "
                     f"{row['max_trials']:,} | {row['final_success']:.2f} |")
    lines += ["", "Suggested layout: easy " + ", ".join(f"({c['x']}, {c['y']})" for c in easy)
              + "; difficult " + ", ".join(f"({c['x']}, {c['y']})" for c in hard)]
    report = "\n".join(lines) + "\n"
    io.write_text(out_dir / "report.md", report)
    return report

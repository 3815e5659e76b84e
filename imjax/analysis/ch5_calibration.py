"""Chapter-5 calibration outputs (issue 16): trials to 95% per candidate sphere and arm, the layout rule,
calibration.csv, layout.json, figures/calibration.png and report.md.

The layout rule [D] (docs/decisions.md): 4 spheres, two on each side of y = 0, at least 10 cm apart; for
3 of them the opposite arm learns at least 1.5× faster than the same-side arm, for 1 the same-side arm
does; each sphere's faster arm learns it within 3× of the others' faster arms. Trials are each
candidate's median replication. If no set meets the rule, the set that misses it least (the sum of the
log-shortfalls of the ratios) is chosen and the report says so.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis.run_info import output_dirs, save_figure, write_markdown  # noqa: E402
from imjax.analysis.scores import trials_to_threshold  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402

ARMS = ("right", "left")
ARM_RATIO, SPREAD, MIN_DISTANCE = 1.5, 3.0, 0.10  # the rule's numbers [D]


def summarise(cfg, table: list[dict], successes: np.ndarray) -> list[dict]:
    """One row per candidate: its centre and, per arm, the median/min/max trials to the threshold and the
    final block's success. successes [rows, blocks, block_trials] 0/1 per training trial."""
    rate = successes.mean(axis=2)
    score = trials_to_threshold(successes.sum(axis=2), cfg.block_trials, cfg.threshold, cfg.max_trials)
    out: dict[int, dict] = {}
    for i, row in enumerate(table):
        c = out.setdefault(row["candidate"], {"candidate": row["candidate"], "x": row["x"], "y": row["y"], "z": row["z"]})
        c.setdefault(row["arm"], []).append((int(score[i]), float(rate[i, -1])))
    rows = []
    for c in out.values():
        entry = {k: c[k] for k in ("candidate", "x", "y", "z")}
        for arm in ARMS:
            s = np.array([v[0] for v in c[arm]])
            entry.update({f"{arm}_median": float(np.median(s)), f"{arm}_min": int(s.min()), f"{arm}_max": int(s.max()),
                          f"{arm}_final": float(np.mean([v[1] for v in c[arm]]))})
        rows.append(entry)
    return rows


def side_of(row: dict) -> str | None:
    """The sphere's side of the sagittal plane (y to the robot's right); None on the plane."""
    return "right" if row["y"] > 0 else "left" if row["y"] < 0 else None


def arm_ratio(row: dict) -> float:
    """Same-side arm's trials / opposite arm's (> 1: the opposite arm is faster)."""
    same = side_of(row)
    other = "left" if same == "right" else "right"
    return row[f"{same}_median"] / row[f"{other}_median"]


def _faster_arm(row: dict, ratio: float) -> str:
    if ratio == 1.0:
        return "neither"
    same = side_of(row)
    return same if ratio < 1 else ("left" if same == "right" else "right")


def _shortfall(ratio: float, want_opposite: bool) -> float:
    r = ratio if want_opposite else 1 / ratio
    return max(0.0, math.log(ARM_RATIO) - math.log(r))


def layout_rule(rows: list[dict]) -> dict:
    """The 4 spheres of the rule (module docstring): right-side pair then left-side pair, each pair upper
    first; with each sphere's arm ratio, faster arm and whether the set meets the rule (penalty 0)."""
    sides = {s: [r for r in rows if side_of(r) == s] for s in ARMS}

    def far(a, b) -> bool:
        return math.dist((a["x"], a["y"], a["z"]), (b["x"], b["y"], b["z"])) >= MIN_DISTANCE - 1e-9

    pairs = {s: [p for p in itertools.combinations(sides[s], 2) if far(*p)] for s in ARMS}
    best = None
    for right_pair, left_pair in itertools.product(pairs["right"], pairs["left"]):
        spheres = list(right_pair) + list(left_pair)
        if not all(far(a, b) for a in right_pair for b in left_pair):
            continue
        ratios = [arm_ratio(r) for r in spheres]
        faster = [min(r["right_median"], r["left_median"]) for r in spheres]
        spread = max(0.0, math.log(max(faster) / min(faster)) - math.log(SPREAD))
        for same_side in range(4):  # which sphere the same-side arm learns faster
            penalty = spread + sum(_shortfall(q, i != same_side) for i, q in enumerate(ratios))
            if best is None or penalty < best[0] - 1e-12:
                best = (penalty, spheres, same_side, ratios, faster)
    if best is None:
        raise ValueError("no two candidates on each side of y = 0 at least 10 cm apart")
    penalty, spheres, same_side, ratios, faster = best
    order = sorted(range(4), key=lambda i: (i >= 2, -spheres[i]["z"]))  # right pair, left pair; upper first
    chosen = [{**{k: spheres[i][k] for k in ("candidate", "x", "y", "z")}, "side": side_of(spheres[i]),
               "same_side_over_opposite": ratios[i], "faster_arm_trials": faster[i],
               "wanted": "same side" if i == same_side else "opposite",
               "faster_arm": _faster_arm(spheres[i], ratios[i])}
              for i in order]
    return {"spheres": chosen, "penalty": penalty, "meets_rule": penalty == 0.0,
            "rule": {"arm_ratio": ARM_RATIO, "spread": SPREAD, "min_distance_m": MIN_DISTANCE}}


def figure_calibration(rows: list[dict], layout: dict, path: Path) -> None:
    """Per candidate (in the robot's frame, y right, z up; one panel per x): the ratio same-side / opposite
    arm's median trials as colour, the faster arm's trials as the marker's size; chosen spheres ringed."""
    xs = sorted({r["x"] for r in rows})
    fig, axes = plt.subplots(1, len(xs), figsize=(max(8.0, 4.4 * len(xs) + 1.6), 4.9), sharex=True, sharey=True,
                             squeeze=False, layout="constrained")
    chosen = {s["candidate"] for s in layout["spheres"]}
    norm = plt.Normalize(-math.log(4), math.log(4))
    for ax, x in zip(axes[0], xs):
        sel = [r for r in rows if r["x"] == x]
        ratio = [math.log(arm_ratio(r)) if side_of(r) else 0.0 for r in sel]
        faster = np.array([min(r["right_median"], r["left_median"]) for r in sel])
        sc = ax.scatter([r["y"] for r in sel], [r["z"] for r in sel], c=ratio, cmap="coolwarm", norm=norm,
                        s=40 + 260 * (faster / max(faster.max(), 1)), edgecolors="k")
        for r in sel:
            ax.annotate(f"R {r['right_median']:,.0f}\nL {r['left_median']:,.0f}", (r["y"], r["z"]), xytext=(0, -14),
                        textcoords="offset points", ha="center", va="top", fontsize=6.5, linespacing=1.0)
            if r["candidate"] in chosen:  # the ring (radius ~ 11 pt) stays above the label
                ax.scatter([r["y"]], [r["z"]], s=480, facecolors="none", edgecolors="k", linewidths=1.8)
        ax.axvline(0, color="gray", ls=":")
        ax.margins(0.15, 0.15)
        ax.xaxis.set_major_locator(plt.MaxNLocator(5))
        ax.set_title(f"x = {x:g} m")
        ax.set_xlabel("y (m; + robot's right)")
    axes[0, 0].set_ylabel("z (m)")
    fig.colorbar(sc, ax=axes[0].tolist(), label="log(same-side / opposite arm's trials)\n> 0: the opposite arm is faster")
    fig.suptitle("One arm's expert per candidate sphere: median trials to 95% (R right arm, L left arm);\n"
                 "colour: which arm is faster; size: the faster arm's trials; ringed: the chosen layout", fontsize=10)
    save_figure(fig, path, 110, tight=False)


def write_report(run: SavedRun) -> str:
    run_dir, fig_dir = output_dirs(run)
    cfg = run.cfg
    rows = summarise(cfg, run.table, run.metrics["trial_success"])
    io.write_csv(run_dir / "calibration.csv", rows)
    try:
        layout = layout_rule(rows)
    except ValueError as e:  # a grid too small for the rule: the candidates are still reported
        layout = {"spheres": [], "penalty": None, "meets_rule": False, "note": str(e)}
    io.write_json(run_dir / "layout.json", layout)
    figure_calibration(rows, layout, fig_dir / "calibration.png")
    L = [f"# Chapter-5 calibration ({len(rows)} candidates × 2 arms × {cfg.replications} replications)", "",
         f"A single expert of one arm per candidate sphere (radius {cfg.world.sphere_radius:g} m), training success "
         f"in blocks of {cfg.block_trials} trials; score = trials at the first block with success ≥ "
         f"{cfg.threshold:.0%} ({cfg.max_trials:,} if never).", "", "![calibration](figures/calibration.png)", "",
         "| x | y | z | right median | right min-max | left median | left min-max | same-side / opposite |",
         "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["x"], r["y"], r["z"])):
        ratio = f"{arm_ratio(r):.2f}" if side_of(r) else "-"
        L.append(f"| {r['x']:g} | {r['y']:g} | {r['z']:g} | {r['right_median']:,.0f} | {r['right_min']:,}-{r['right_max']:,} "
                 f"| {r['left_median']:,.0f} | {r['left_min']:,}-{r['left_max']:,} | {ratio} |")
    if not layout["spheres"]:
        return write_markdown(run_dir, L + ["", f"## No layout: {layout['note']}", ""])
    verdict = ("meets the rule" if layout["meets_rule"] else
               f"**no set meets the rule**; the closest (penalty {layout['penalty']:.3f}) is used")
    L += ["", f"## The layout ({verdict})", "", "| sphere | centre | side | same-side / opposite | faster arm | "
          "its trials | wanted |", "|---|---|---|---|---|---|---|"]
    for i, s in enumerate(layout["spheres"], 1):
        L.append(f"| {i} | ({s['x']:g}, {s['y']:g}, {s['z']:g}) | {s['side']} | {s['same_side_over_opposite']:.2f} | "
                 f"{s['faster_arm']} | {s['faster_arm_trials']:,.0f} | {s['wanted']} faster |")
    return write_markdown(run_dir, L + [""])

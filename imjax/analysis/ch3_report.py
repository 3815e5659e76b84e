"""Chapter-3 outputs (models.md §2.4-2.5): final measures per set-up, condition, Re and variant,
Kruskal-Wallis with Dunn across the conditions, the chapter's qualitative findings per variant (the
sensitivity map of §2.5), the learning curves, report.md.

A replication's final value of a measure is its mean over the last FINAL_TESTS tests [D] (one test is
50 trials: a single one is noisy). The measures are systems/dopamine.TEST_MEASURES (fractions of test
trials or steps, from the test's counts) and, per training segment, the fraction of trials eaten and
the event reinforcements per step (REWARD_EVENTS).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis import study_table as st  # noqa: E402
from imjax.analysis.ch3_study import FADE, FINDINGS, RISE, SMOOTH_BLOCKS, rise_and_fade  # noqa: E402
from imjax.analysis.run_info import (  # noqa: E402
    device_text,
    output_dirs,
    save_figure,
    wall_time_text,
    write_markdown,
)
from imjax.analysis.score_plots import THOUSANDS  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402
from imjax.systems.dopamine import CONDITIONS, REWARD_EVENTS, TEST_MEASURES, test_fractions  # noqa: E402

FINAL_TESTS = 10  # [D] tests averaged for a replication's final value
FINAL_COLUMNS = 6  # panels a row in the final-eaten figure (one row per set-up at full scale)
EATS = 0.05  # [D] a median final eaten fraction under this is "does not eat"; the first block above it, "eats"
CHANCE_TRIALS = 10_000  # [D] the first training trials in which extrinsic's chance eats are counted
GRASP_LOCK = (0.02, 0.98)  # [D] final grasp-on share of test steps: under / over = locked never-on / always-on
STUDY_ORDER = ("intrinsic", "subtasks", "extrinsic")  # set-up 1's ordering by food eaten (docs/study_results.md)
COLOURS = {c: plt.cm.tab10(i) for i, c in enumerate(CONDITIONS)}
EVENT_COLOURS = {"Rf": "tab:blue", "Rt": "tab:red", "Rf_distractor": "tab:gray"}  # one colour per event, every row
ZOOM_TRIALS = 100_000  # §2.4: the zoom on the first 100,000 trials of intrinsic
CURVE_POINTS = 200  # [D] points per cell of curves.csv (the tests thinned evenly)


class Analysis(NamedTuple):
    run: SavedRun
    x_trials: np.ndarray  # trials at each test (= at each training block's end)
    measures: dict[str, np.ndarray]  # TEST_MEASURES -> [rows, tests]
    block_eaten: np.ndarray  # [rows, segments] fraction of the training block's trials eaten
    rewards: np.ndarray  # [rows, segments, REWARD_EVENTS] received per step
    cells: dict[tuple, list[int]]  # (setup, condition, Re, variant) -> table rows
    final: dict[tuple, dict]  # cell -> measure -> [replications] final values
    tests: dict[tuple, dict]  # (setup, Re, variant) -> kruskal_dunn of the final eaten fraction across conditions

    def keys(self, variant=None) -> list[tuple]:
        """(setup, Re, variant) of the run, in the order of its table (one variant's, if given)."""
        return [k for k in dict.fromkeys((c[0], c[2], c[3]) for c in self.cells) if variant in (None, k[2])]

    @property
    def variants(self) -> list[str]:
        return list(dict.fromkeys(c[3] for c in self.cells))

    def cell_rows(self, key: tuple, condition: str) -> list[int]:
        return self.cells.get((key[0], condition, key[1], key[2]), [])


def analyse(run: SavedRun) -> Analysis:
    p = run.cfg.protocol
    measures = test_fractions(run.metrics["test_success"], p.test_trials)
    k = min(FINAL_TESTS, run.metrics["test_success"].shape[1])
    cells: dict[tuple, list[int]] = {}
    for i, r in enumerate(run.table):
        cells.setdefault((r["setup"], r["condition"], r["reward_eat"], r["variant"]), []).append(i)
    final = {c: {m: measures[m][idx, -k:].mean(axis=1) for m in TEST_MEASURES} for c, idx in cells.items()}
    tests = {}
    for key in dict.fromkeys((c[0], c[2], c[3]) for c in cells):
        tests[key] = kruskal_dunn({c[1]: final[c]["eaten"] for c in cells if (c[0], c[2], c[3]) == key})
    x = (np.arange(run.metrics["test_success"].shape[1]) + 1) * p.trials_per_segment
    block_eaten = run.metrics["eaten_trials"] / np.float32(p.trials_per_segment)
    return Analysis(run, x, measures, block_eaten, run.metrics["reward_events_per_step"], cells, final, tests)


def _label(key: tuple, variant: bool = True) -> str:
    out = f"set-up {key[0]}, Re {key[1]:g}"
    return out + (f", {key[2]}" if variant else "")


# -- the chapter's qualitative findings, per variant (§2.5's sensitivity map) ---------------------------

class View(NamedTuple):
    """One variant's part of an analysis (what a finding measures: analysis/ch3_study.py)."""

    a: Analysis
    variant: str


def _final_median(a: Analysis, key: tuple, condition: str, measure: str = "eaten") -> float:
    return float(np.median(a.final[(key[0], condition, key[1], key[2])][measure]))


def mechanisms(a: Analysis, cell: tuple) -> dict:
    """What a cell's replications did (§2.5's mechanisms): final shares, grasps locked never-on / always-on,
    the first trial at which the median training block ate ≥ EATS, and (intrinsic) when Rf peaked and
    fell to half its peak."""
    idx, f = a.cells[cell], a.final[cell]
    eats = np.nonzero(np.median(a.block_eaten[idx], axis=0) >= EATS)[0]
    out = {m: float(np.median(f[m])) for m in ("eaten", "look_trials", "touch_trials", "hold_trials", "grasp_steps")}
    never, always = f["grasp_steps"] < GRASP_LOCK[0], f["grasp_steps"] > GRASP_LOCK[1]
    out |= {"grasp_never": int(never.sum()), "grasp_always": int(always.sum()), "n": len(idx),
            "eaten_grasp_never": float(f["eaten"][never].mean()) if never.any() else None,
            "eaten_grasp_always": float(f["eaten"][always].mean()) if always.any() else None,
            "first_eating_trial": int(a.x_trials[eats[0]]) if eats.size else None}
    rf = np.median(a.rewards[idx, :, REWARD_EVENTS.index("Rf")], axis=0)
    for name, blocks in (("rf", SMOOTH_BLOCKS), ("rf_block", 1)):  # smoothed (the verdicts') and block by block
        r = rise_and_fade(rf, blocks)
        if r["peak"] > 0:
            out |= {f"{name}_first": r["first"], f"{name}_peak": r["peak"],
                    f"{name}_peak_trial": int(a.x_trials[r["peak_block"]]), f"{name}_rose": r["rose"],
                    f"{name}_faded": r["faded"], f"{name}_half_trial": None if r["half_block"] is None
                    else int(a.x_trials[r["half_block"]])}
    return out


# -- numbers and figures ------------------------------------------------------------------------------

def write_numbers(a: Analysis, run_dir: Path, findings: list[dict], mech: dict) -> None:
    rows = [{"setup": r["setup"], "condition": r["condition"], "reward_eat": r["reward_eat"], "variant": r["variant"],
             "rep": r["rep"], **{f"final_{m}": float(a.final[c][m][n]) for m in TEST_MEASURES}}
            for c, idx in a.cells.items() for n, r in enumerate(a.run.table[i] for i in idx)]
    io.write_csv(run_dir / "scores.csv", rows)
    step = max(1, len(a.x_trials) // CURVE_POINTS)
    curves = []
    for c, idx in a.cells.items():
        for j in range(step - 1, len(a.x_trials), step):
            curves.append({"setup": c[0], "condition": c[1], "reward_eat": c[2], "variant": c[3],
                           "trials": int(a.x_trials[j]),
                           **{m: float(np.median(a.measures[m][idx, j])) for m in TEST_MEASURES},
                           "block_eaten": float(np.median(a.block_eaten[idx, j])),
                           **{e: float(np.median(a.rewards[idx, j, n])) for n, e in enumerate(REWARD_EVENTS)}})
    io.write_csv(run_dir / "curves.csv", curves)
    io.write_json(run_dir / "stats.json", {
        "final": f"mean of the last {FINAL_TESTS} tests", "measures": list(TEST_MEASURES),
        "curves_csv": f"medians over replications at every {step}th test",
        "summary": {_label((c[0], c[2], c[3])) + f", {c[1]}": {m: {"mean": float(v.mean()), "median": float(np.median(v))}
                                                             for m, v in f.items()} for c, f in a.final.items()},
        "kruskal_wallis_dunn_eaten": {_label(k): t for k, t in a.tests.items()},
        "findings_by_variant": findings,
        "mechanisms": {_label((c[0], c[2], c[3])) + f", {c[1]}": m for c, m in mech.items()}})


def _band(ax, x, y, colour, label=None):
    q25, q50, q75 = np.percentile(y, [25, 50, 75], axis=0)
    ax.plot(x, q50, color=colour, label=label, lw=1.2)
    ax.fill_between(x, q25, q75, color=colour, alpha=0.15, lw=0)


def _finish(ax, title, fraction=True):
    ax.set_title(title, fontsize=8)
    if fraction:
        ax.set_ylim(-0.02, 1.02)
    ax.xaxis.set_major_formatter(THOUSANDS)
    ax.tick_params(labelsize=7)


def _title(fig, text: str, fontsize: int = 10) -> None:
    """The figure's title above its panels: wrapped to the figure's width, the panels laid out tight below
    its band (tight_layout alone lets a tall figure's title run into its first row's titles)."""
    width, height = fig.get_size_inches()
    lines = textwrap.wrap(text, max(20, int(width * 72 / (0.6 * fontsize))))  # ~0.6 em a character
    band = 0.3 + 0.2 * len(lines)
    fig.tight_layout(rect=(0, 0, 1, 1 - band / height))  # before the title, which it would make room for again
    fig.suptitle("\n".join(lines), fontsize=fontsize, y=1 - 0.12 / height, va="top")


def figure_curves(a: Analysis, fig_dir: Path, variant: str) -> None:
    """Per set-up and Re (one variant): % eaten in tests and in training, % of test steps foveating the food,
    touching, grasping, and Rf, Rt per step vs trials, a line per condition (median, IQR shaded)."""
    panels = [("eaten", "eaten (of test trials)"), ("block", "eaten in training (of block trials)"),
              ("look_steps", "food in the fovea (of test steps)"), ("touch_steps", "touching (of test steps)"),
              ("grasp_steps", "grasp on (of test steps)"), ("Rf", "Rf received per step (training)"),
              ("Rt", "Rt received per step (training)")]
    keys = a.keys(variant)
    fig, axes = plt.subplots(len(keys), len(panels), figsize=(2.9 * len(panels), 2.6 * len(keys) + 0.9),
                             squeeze=False, sharex=True)
    for row, key in zip(axes, keys):
        for cond in CONDITIONS:
            idx = a.cell_rows(key, cond)
            if not idx:
                continue
            for ax, (m, _) in zip(row, panels):
                y = (a.block_eaten[idx] if m == "block" else a.rewards[idx, :, REWARD_EVENTS.index(m)] if m in REWARD_EVENTS
                     else a.measures[m][idx])
                _band(ax, a.x_trials, y, COLOURS[cond], cond)
        for ax, (m, title) in zip(row, panels):
            _finish(ax, f"{_label(key, False)}\n{title}", fraction=m not in REWARD_EVENTS)
    for ax in axes[-1]:
        ax.set_xlabel("training trials", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    _title(fig, f"Chapter 3 ({variant}): learning curves per condition (median over replications, IQR shaded)")
    save_figure(fig, fig_dir / "curves.png", 100, tight=False)


def figure_zoom(a: Analysis, fig_dir: Path, variant: str) -> None:
    """§2.4's zoom: the intrinsic condition over its first ZOOM_TRIALS trials: looks, touches and holds (% of
    test trials with one) and the event reinforcements Rf, Rt (and Rf of the distractor) per step."""
    keys = [k for k in a.keys(variant) if a.cell_rows(k, "intrinsic")]
    if not keys:
        return
    n = int(np.searchsorted(a.x_trials, ZOOM_TRIALS, side="right")) or len(a.x_trials)
    fig, axes = plt.subplots(len(keys), 2, figsize=(9.5, 2.8 * len(keys) + 0.8), squeeze=False, sharex=True)
    for (ax_l, ax_r), key in zip(axes, keys):
        idx, x = a.cell_rows(key, "intrinsic"), a.x_trials[:n]
        for m, colour in (("look_trials", "tab:blue"), ("touch_trials", "tab:orange"), ("hold_trials", "tab:green"),
                          ("eaten", "black")):
            _band(ax_l, x, a.measures[m][idx, :n], colour, m.replace("_trials", "").replace("eaten", "eat"))
        events = [e for e in REWARD_EVENTS if key[0] == 2 or e != "Rf_distractor"]
        for e in events:
            _band(ax_r, x, a.rewards[idx, :n, REWARD_EVENTS.index(e)], EVENT_COLOURS[e], e)
        _finish(ax_l, f"{_label(key, False)}, intrinsic: test trials with the event")
        _finish(ax_r, f"{_label(key, False)}, intrinsic: reinforcement per step (training)", fraction=False)
        ax_l.set_ylabel("fraction of test trials", fontsize=8)
        ax_r.set_ylabel("per step", fontsize=8)
    for ax in axes[-1]:  # one legend a column, under its last panel (inside, it hid the curves)
        ax.set_xlabel("training trials", fontsize=8)
        ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.25), frameon=False)
    _title(fig, f"Chapter 3 ({variant}): the intrinsic condition's first {int(x[-1]):,} trials")
    save_figure(fig, fig_dir / "zoom_intrinsic.png", 110, tight=False)


def figure_final_eaten(a: Analysis, fig_dir: Path, variant: str) -> None:
    """Box plots of the final % eaten per condition with one point per replication, a panel per set-up and
    Re (at most FINAL_COLUMNS panels a row)."""
    keys = a.keys(variant)
    n_cols = min(len(keys), FINAL_COLUMNS)
    n_rows = -(-len(keys) // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.2 * n_cols + 0.6, 3.4 * n_rows + 0.6), squeeze=False,
                             sharey=True)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    jitter = np.random.default_rng(0)
    for ax, key in zip(axes.flat, keys):
        conds = [c for c in CONDITIONS if a.cell_rows(key, c)]
        values = [a.final[(key[0], c, key[1], key[2])]["eaten"] for c in conds]
        ax.boxplot(values, tick_labels=conds, showfliers=False)
        for i, (c, v) in enumerate(zip(conds, values)):
            ax.scatter(i + 1 + jitter.uniform(-0.15, 0.15, len(v)), v, s=10, color=COLOURS[c], alpha=0.7, zorder=3)
        k = a.tests[key].get("kruskal")
        ax.set_title(_label(key, False) + (f"\nKruskal-Wallis p = {k['p']:.2g}" if k else ""), fontsize=9)
        ax.set_ylim(-0.04, 1.04)
        ax.tick_params(labelsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel(f"eaten (fraction of test trials,\nlast {FINAL_TESTS} tests)", fontsize=8)
    _title(fig, f"Chapter 3 ({variant}): final food eaten, one point per replication")
    save_figure(fig, fig_dir / "final_eaten.png", 110, tight=False)


def figure_eaten_vs_re(a: Analysis, fig_dir: Path, variant: str) -> None:
    """Final % eaten against Re per condition (median, IQR bars), a panel per set-up: the Re sweep."""
    setups = list(dict.fromkeys(k[0] for k in a.keys(variant)))
    res = sorted(dict.fromkeys(k[1] for k in a.keys(variant)))
    if len(res) < 2:
        return
    fig, axes = plt.subplots(1, len(setups), figsize=(4.6 * len(setups), 3.8), squeeze=False, sharey=True)
    for ax, setup in zip(axes[0], setups):
        for j, cond in enumerate(CONDITIONS):
            pts = [(re, a.final[(setup, cond, re, variant)]["eaten"]) for re in res if (setup, cond, re, variant) in a.final]
            if not pts:
                continue
            x = np.array([p[0] for p in pts]) + (j - 1) * 0.4
            q25, q50, q75 = np.array([np.percentile(p[1], [25, 50, 75]) for p in pts]).T
            ax.errorbar(x, q50, yerr=[q50 - q25, q75 - q50], marker="o", ms=4, capsize=3, color=COLOURS[cond], label=cond)
        ax.set_title(f"set-up {setup}", fontsize=9)
        ax.set_xlabel("reward for eating Re")
        ax.set_xticks(res)
        ax.set_ylim(-0.02, 1.02)
    axes[0, 0].set_ylabel(f"final eaten (last {FINAL_TESTS} tests)")
    axes[0, 0].legend(fontsize=8)
    _title(fig, f"Chapter 3 ({variant}): final food eaten vs Re (median, interquartile bars)")
    save_figure(fig, fig_dir / "eaten_vs_re.png", 110, tight=False)


def figure_setup2_eye(a: Analysis, fig_dir: Path, variant: str) -> None:
    """Set-up 2's eye: the share of test steps with the food or the distractor in the fovea, and Rf of each,
    per condition (Re of the run's first value)."""
    keys = [k for k in a.keys(variant) if k[0] == 2]
    if not keys:
        return
    key = keys[0]
    conds = [c for c in CONDITIONS if a.cell_rows(key, c)]
    fig, axes = plt.subplots(2, len(conds), figsize=(3.8 * len(conds), 5.6), squeeze=False, sharex=True)
    for j, cond in enumerate(conds):
        idx = a.cell_rows(key, cond)
        _band(axes[0, j], a.x_trials, a.measures["look_steps"][idx], "tab:green", "food")
        _band(axes[0, j], a.x_trials, a.measures["look_distractor_steps"][idx], "tab:gray", "distractor")
        _band(axes[1, j], a.x_trials, a.rewards[idx, :, REWARD_EVENTS.index("Rf")], "tab:green", "R food (Rf)")
        _band(axes[1, j], a.x_trials, a.rewards[idx, :, REWARD_EVENTS.index("Rf_distractor")], "tab:gray",
              "R other (Rf of the distractor)")
        _finish(axes[0, j], f"{cond}: in the fovea (of test steps)")
        _finish(axes[1, j], f"{cond}: received per step (training)", fraction=False)
        axes[1, j].set_xlabel("training trials", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    _title(fig, f"Chapter 3 ({variant}), {_label(key, False)}: the eye with a distractor")
    save_figure(fig, fig_dir / "setup2_eye.png", 110, tight=False)


def figure_sensitivity(a: Analysis, fig_dir: Path) -> None:
    """§2.5's map: a row per variant (its first set-up and Re): % eaten per condition, and the looks,
    touches, holds and grasps that show where learning stopped."""
    variants = a.variants
    panels = [("eaten", "eaten (of test trials)"), ("look_trials", "trials with a look"),
              ("touch_trials", "trials with a touch"), ("hold_trials", "trials with a hold"),
              ("grasp_steps", "grasp on (of test steps)")]
    fig, axes = plt.subplots(len(variants), len(panels), figsize=(2.8 * len(panels), 1.9 * len(variants) + 1.0),
                             squeeze=False, sharex=True, sharey=True)
    for r, (row, variant) in enumerate(zip(axes, variants)):
        key = a.keys(variant)[0]
        for cond in CONDITIONS:
            idx = a.cell_rows(key, cond)
            for ax, (m, _) in zip(row, panels):
                if idx:
                    _band(ax, a.x_trials, a.measures[m][idx], COLOURS[cond], cond)
        for j, (ax, (_, title)) in enumerate(zip(row, panels)):
            _finish(ax, title if r == 0 else "")
            if j == 0:
                label = "\n+".join(part.replace("=", "=\n") if len(part) > 24 else part for part in variant.split("+"))
                ax.set_ylabel(label, fontsize=7, rotation=0, ha="right", va="center")
    for ax in axes[-1]:
        ax.set_xlabel("training trials", fontsize=8)
    axes[0, 0].legend(fontsize=6)
    _title(fig, "Chapter 3, §2.5 sensitivity map: each [D] choice varied alone (median over replications, IQR)")
    save_figure(fig, fig_dir / "sensitivity.png", 90, tight=False)


# -- report.md ----------------------------------------------------------------------------------------

def _map_markdown(rows: list[dict], variants: list[str]) -> list[str]:
    """The findings measured on some variant, a row per variant (the transpose of study_table.markdown: many
    variants, few findings); the others are named after it."""
    unmeasured = [r for r in rows if all(r["ours"][v]["verdict"] == st.NOT_MEASURED for v in variants)]
    rows = [r for r in rows if r not in unmeasured]
    L = ["| variant | " + " | ".join(r["finding"] for r in rows) + " |", "|---|" + "---|" * len(rows)]
    for v in variants:
        L.append(f"| {v} | " + " | ".join(f"**{r['ours'][v]['verdict']}**: {r['ours'][v]['ours']}".replace("|", "/")
                                          for r in rows) + " |")
    L += ["", "Study side: " + "; ".join(f"{r['finding']}: {r['study']}" for r in rows) + ".", ""]
    if unmeasured:
        L += [f"Not measurable on this run ({len(unmeasured)} of the study's findings: they need set-up 2 or the Re "
              "sweep): " + "; ".join(r["finding"] for r in unmeasured) + ".", ""]
    return L


def _mechanism_markdown(mech: dict) -> list[str]:
    L = ["| set-up | Re | variant | condition | n | eaten | look | touch | hold | grasp | grasp never / always on "
         "| eaten if never / always on | first trial eating ≥ 5% | Rf peak / half | ",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c, m in mech.items():
        rf = f"{m['rf_peak_trial']:,} / {m['rf_half_trial']:,}" if m.get("rf_half_trial") else (
            f"{m['rf_peak_trial']:,} / -" if "rf_peak_trial" in m else "-")
        first = f"{m['first_eating_trial']:,}" if m["first_eating_trial"] else "never"
        split = " / ".join("-" if m[f"eaten_grasp_{k}"] is None else f"{m[f'eaten_grasp_{k}']:.2f}"
                           for k in ("never", "always"))
        L.append(f"| {c[0]} | {c[2]:g} | {c[3]} | {c[1]} | {m['n']} | {m['eaten']:.2f} | {m['look_trials']:.2f} | "
                 f"{m['touch_trials']:.2f} | {m['hold_trials']:.2f} | {m['grasp_steps']:.2f} | {m['grasp_never']} / "
                 f"{m['grasp_always']} | {split} | {first} | {rf} |")
    return L + [""]


def _span(values, fmt: str = ",.0f") -> str:
    """'a' or 'a-b': the range of some numbers."""
    lo, hi = min(values), max(values)
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"


def _finding_number(key: str) -> int:
    """A finding's row number in the study table."""
    return [f.key for f in FINDINGS].index(key) + 1


def reading(a: Analysis, rows: list[dict], mech: dict, variant: str) -> list[str]:
    """What the run shows, in sentences computed from its numbers (§2.5 asks for the mechanism that blocks a
    finding): who eats most, the grasp lock, the unsmoothed Rf, the sub-tasks eye, on one variant's cells;
    with several variants, which findings each reproduces."""
    L, all_mech = [], mech
    mech = {c: m for c, m in mech.items() if c[3] == variant}
    keys = [k for k in a.keys(variant) if all(a.cell_rows(k, c) for c in STUDY_ORDER)]
    for setup in dict.fromkeys(k[0] for k in keys):
        ks = [k for k in keys if k[0] == setup]
        med = {k: {c: _final_median(a, k, c) for c in STUDY_ORDER} for k in ks}
        top = sum(max(med[k], key=med[k].get) == "intrinsic" and med[k]["intrinsic"] >= EATS for k in ks)
        L.append(f"- **Who eats, set-up {setup}.** Intrinsic has the highest median final eaten fraction (and at "
                 f"least {EATS:g}) at {top} of {len(ks)} Re values. Medians per Re (intrinsic / sub-tasks / "
                 "extrinsic): " + "; ".join(f"{k[1]:g}: " + " / ".join(f"{med[k][c]:.2f}" for c in STUDY_ORDER)
                                           for k in ks) + ".")
    ext = [c for c in mech if c[1] == "extrinsic"]
    if ext:
        tps = a.run.cfg.protocol.trials_per_segment
        early = max(1, CHANCE_TRIALS // tps)
        chance = {c: a.run.metrics["eaten_trials"][a.cells[c], :early].sum(axis=1) for c in ext}
        onset = [mech[c]["first_eating_trial"] for c in ext if mech[c]["first_eating_trial"]]
        L.append(f"- **Extrinsic (R = Re only).** Its arm eats by chance before it has learnt anything: "
                 f"a median of {_span([float(np.median(x)) for x in chance.values()], '.1f')} eaten trials per "
                 f"replication in its first {early * tps:,} training trials (per cell; at most "
                 f"{max(int(x.max()) for x in chance.values())} in one replication), and each eat pays Re. "
                 f"Its median training block first eats ≥ {EATS:g} at "
                 + (f"{_span(onset)} trials ({len(onset)} of {len(ext)} cells)" if onset else "no point") + ".")
    by_condition = {cond: [m for c, m in mech.items() if c[1] == cond] for cond in CONDITIONS}
    by_condition = {cond: ms for cond, ms in by_condition.items() if ms}
    ms = [m for group in by_condition.values() for m in group]
    locked = sum(m["grasp_never"] + m["grasp_always"] for m in ms)
    never = [m["eaten_grasp_never"] for m in ms if m["eaten_grasp_never"] is not None]
    always = {cond: [m["eaten_grasp_always"] for m in group if m["eaten_grasp_always"] is not None]
              for cond, group in by_condition.items()}
    L.append(f"- **The grasp lock (§2.2).** {locked} of {sum(m['n'] for m in ms)} replications end with the grasp "
             f"locked never-on or always-on (final grasp-on share of test steps under {GRASP_LOCK[0]} or over "
             f"{GRASP_LOCK[1]}). "
             + (f"The never-on ones eat at most {max(never):.2f} (mean over their last tests, per cell). " if never else "")
             + "Eaten with the grasp always on, per condition (range over cells of the mean): "
             + "; ".join(f"{cond} {_span(x, '.2f')}" for cond, x in always.items() if x)
             + ". Locked never-on: " + "; ".join(f"{cond} {sum(m['grasp_never'] for m in group)} of "
                                                f"{sum(m['n'] for m in group)}" for cond, group in by_condition.items())
             + ".")
    intrinsic = [m for c, m in mech.items() if c[1] == "intrinsic" and "rf_block_peak" in m]
    if intrinsic:
        rose = [m for m in intrinsic if m["rf_block_rose"]]
        faded = [m for m in intrinsic if m["rf_block_faded"]]
        halved = [m for m in intrinsic if m["rf_block_half_trial"] is not None]
        first_peak = sum(m["rf_peak_trial"] == int(a.x_trials[0]) for m in intrinsic)
        L.append(f"- **Rf, block by block (finding {_finding_number('s1_rf')}).** Without the running mean, the "
                 "intrinsic median Rf goes from "
                 f"{_span([m['rf_block_first'] for m in intrinsic], '.3f')} per step in the first block to a peak of "
                 f"{_span([m['rf_block_peak'] for m in intrinsic], '.3f')} at "
                 f"{_span([m['rf_block_peak_trial'] for m in intrinsic])} trials, and falls to half of it by "
                 f"{_span([m['rf_block_half_trial'] for m in halved]) if halved else 'never'} trials; by the verdict's "
                 f"rule it rises (peak ≥ {RISE:g}× the first) in {len(rose)} of {len(intrinsic)} cells and fades (last ≤ "
                 f"{FADE:g}× the peak) in {len(faded)}. The verdict smooths with a "
                 f"centred mean of {SMOOTH_BLOCKS} blocks ({SMOOTH_BLOCKS * a.run.cfg.protocol.trials_per_segment:,} "
                 f"trials) [D, chosen before the run], which puts the peak at the first block in {first_peak} of "
                 f"{len(intrinsic)} cells" + ("; the zoom figure shows the rise it flattens." if first_peak else "."))
    sub = [(c, m) for c, m in mech.items() if c[1] == "subtasks"]
    if sub:
        look = {s: [float(np.median(a.final[c]["look_steps"])) for c, _ in sub if c[0] == s] for s in (1, 2)}
        other = [float(np.median(a.final[c]["look_distractor_steps"])) for c, _ in sub if c[0] == 2]
        for setup in (1, 2):
            cells = [(c, m) for c, m in sub if c[0] == setup]
            if not cells:
                continue
            eats = [f"{c[2]:g}" for c, m in cells if m["eaten"] >= EATS]
            eye = f"the eye on the food in {_span(look[setup], '.2f')} of test steps"
            if setup == 2:
                eye += f", on the distractor in {_span(other, '.2f')}"
            L.append(f"- **Sub-tasks (P ≡ 0), set-up {setup}.** Rf and Rt never fade: every step with the food in the "
                     f"fovea or touched pays 1. Medians per cell: {eye}; the arm touches in "
                     f"{_span([m['touch_trials'] for _, m in cells], '.2f')} of test trials and holds in "
                     f"{_span([m['hold_trials'] for _, m in cells], '.2f')}; it eats (median ≥ {EATS:g}) at "
                     f"{len(eats)} of {len(cells)} Re values" + (f" ({', '.join(eats)})" if eats else "")
                     + ". A held food keeps the touch sensor on, so a hold pays Rt = 1 a step for as long as it "
                     "lasts (discounted, up to 1 / (1 − γ) = "
                     f"{1 / (1 - a.run.cfg.learning.gamma):.0f} at γ = {a.run.cfg.learning.gamma:g}), where eating pays "
                     "Re once and ends the trial.")
    variants = a.variants
    if len(variants) > 1:
        L += ["", f"Across the {len(variants)} variants (verdicts of the map above):", ""]
        for r in rows:
            hold = [v for v in variants if r["ours"][v]["verdict"] == st.REPRODUCED]
            L.append(f"- *{r['finding']}*: reproduced by " + (", ".join(hold) if hold else "no variant") + ".")
        block = {v: [m for c, m in all_mech.items() if c[3] == v and c[1] == "intrinsic" and "rf_block_peak" in m]
                 for v in variants}
        both = [v for v, ms in block.items() if ms and all(m["rf_block_rose"] and m["rf_block_faded"] for m in ms)]
        L.append(f"- Rf block by block (no running mean) rises ≥ {RISE:g}× and fades in {len(both)} of {len(variants)} "
                 "variants" + (f"; not in {', '.join(v for v in variants if v not in both)}" if len(both) < len(variants)
                               else "") + ".")
        sub = {v: np.concatenate([a.final[c]["eaten"] for c in a.cells if c[3] == v and c[1] == "subtasks"] or [[]])
               for v in variants}
        eating = [f"{v} ({int(np.sum(x >= EATS))} of {x.size}, at most {x.max():.2f})" for v, x in sub.items()
                  if x.size and x.max() >= EATS]
        L.append(f"- Sub-tasks replications eating at least {EATS:g} of their last tests' trials: "
                 + ("; ".join(eating) if eating else "none, in any variant") + ".")
    return L + [""]


def study_table_lines(a: Analysis, variant: str) -> list[str]:
    """The study-vs-imjax table of a run of one variant, with a column per run that its report_with.toml sets
    beside it (``[layouts]``: the earlier defaults' run, say), each measured on its own default variant."""
    columns = st.by_layout(a, analyse)
    views = {label: View(x, variant if x is a else "default") for label, x in columns.items()}
    rows = st.compare(FINDINGS, views, kind="")
    notes = st.run_notes(columns)
    return ["## Study vs imjax: the chapter's findings", "",
            "One row per finding of the study (docs/study_results.md), per set-up where the study gives it per "
            "set-up (set-up 2 has its own ordering: there the study finds extrinsic ≈ sub-tasks). Each reads the "
            f"replications' final eaten fractions (mean of the last {FINAL_TESTS} tests), medians per cell, and "
            "Kruskal-Wallis with Dunn at the study's levels; a difference counts only in the study's direction and "
            "when significant. The thresholds for the study's words ('learns', 'stays low', …) are [D], fixed "
            "before the run: `imjax/analysis/ch3_study.py`, docs/decisions.md ('Chapter-3 verdict rules').", "",
            *st.markdown(rows, notes, kind="")]


def answers(a: Analysis, variant: str) -> list[str]:
    """Set-up 1's sub-tasks (does it touch, grasp and eat?) and the grasp lock, in numbers, beside each run that
    report_with.toml sets beside this one (the earlier defaults, say): what the study's equations changed."""
    columns = st.by_layout(a, analyse)
    runs = {label: (x, variant if x is a else "default") for label, x in columns.items()}

    def sub_tasks(x: Analysis, v: str) -> str:
        ks = [k for k in x.keys(v) if k[0] == 1 and x.cell_rows(k, "subtasks")]
        parts = []
        for k in ks:
            f = x.final[(1, "subtasks", k[1], v)]
            parts.append(f"Re {k[1]:g}: touch {np.median(f['touch_trials']):.2f}, hold {np.median(f['hold_trials']):.2f}, "
                         f"eat {np.median(f['eaten']):.2f} ({int(np.sum(f['eaten'] >= EATS))} of {f['eaten'].size} "
                         f"replications eat ≥ {EATS:g})")
        return "; ".join(parts) if parts else "no set-up-1 sub-tasks cells"

    def locked(x: Analysis, v: str) -> str:
        cells = [c for c in x.cells if c[3] == v]
        grasp = np.concatenate([x.final[c]["grasp_steps"] for c in cells])
        never, always = int(np.sum(grasp < GRASP_LOCK[0])), int(np.sum(grasp > GRASP_LOCK[1]))
        return f"{never + always} of {grasp.size} ({never} never-on, {always} always-on)"

    L = ["## What the study's equations changed (issue 42's questions, in numbers)", "",
         "- **Does sub-tasks learn to touch, grasp and eat in set-up 1?** Medians over replications of the final "
         "shares of test trials with a touch, a hold and food eaten:"]
    L += [f"  - {label}: {sub_tasks(x, v)}." for label, (x, v) in runs.items()]
    L += [f"- **Does the grasp still lock?** Replications whose final grasp-on share of test steps is under "
          f"{GRASP_LOCK[0]} (never on) or over {GRASP_LOCK[1]} (always on):"]
    L += [f"  - {label}: {locked(x, v)}." for label, (x, v) in runs.items()]
    return L + [""]


def write_report(run: SavedRun) -> str:
    run_dir, fig_dir = output_dirs(run)
    a = analyse(run)
    variants = a.variants
    rows = st.compare(FINDINGS, {v: View(a, v) for v in variants})
    mech = {c: mechanisms(a, c) for c in a.cells}
    write_numbers(a, run_dir, rows, mech)
    main = "default" if "default" in variants else variants[0]
    for figure in (figure_curves, figure_zoom, figure_final_eaten, figure_eaten_vs_re, figure_setup2_eye):
        figure(a, fig_dir, main)
    cfg, manifest = run.cfg, run.manifest
    L = ["# Chapter 3: the dopamine model (eye and arm learn to foveate, touch, grasp and eat)", "",
         f"{len(run.table)} replications, {int(a.x_trials[-1]):,} trials each (of {cfg.protocol.trials:,}), a test of "
         f"{cfg.protocol.test_trials} trials every {cfg.protocol.trials_per_segment}. Device: {device_text(manifest)}. "
         f"{wall_time_text(manifest)} Git commit {manifest.get('git_commit')}.", ""]
    if len(variants) > 1:
        figure_sensitivity(a, fig_dir)
        L += ["## The sensitivity map (§2.5): the chapter's findings per variant", "",
              "Each variant changes the [D] choices it names and keeps the config's others; every variant runs "
              "from the same keys (common random numbers).", ""]
        L += _map_markdown(rows, variants) + ["![sensitivity map](figures/sensitivity.png)", ""]
    else:
        L += study_table_lines(a, main) + answers(a, main)
    L += [f"## Reading (computed from the run's numbers; variant {main})", ""] + reading(a, rows, mech, main)
    L += ["## What the replications did (the mechanisms of §2.5)", "",
          f"Medians over replications of the final values; grasp locked: final grasp-on share of test steps under "
          f"{GRASP_LOCK[0]} or over {GRASP_LOCK[1]}; Rf peak / half: the training trial at which the median Rf "
          f"(centred running mean of {SMOOTH_BLOCKS} blocks) peaked and fell to half its peak.", ""]
    L += _mechanism_markdown(mech)
    L += [f"## Final measures of {main} (mean over replications of each one's mean over its last "
          f"{min(FINAL_TESTS, len(a.x_trials))} tests)", "",
          "| set-up | condition | Re | n | " + " | ".join(TEST_MEASURES) + " |",
          "|---|---|---|---|" + "---|" * len(TEST_MEASURES)]
    for c, f in a.final.items():
        if c[3] == main:
            L.append(f"| {c[0]} | {c[1]} | {c[2]:g} | {len(a.cells[c])} | " + " | ".join(f"{f[m].mean():.3f}"
                                                                                  for m in TEST_MEASURES) + " |")
    L += ["", "## Kruskal-Wallis across the conditions (final eaten fraction), Dunn post-hoc (Bonferroni)", ""]
    for key, t in a.tests.items():
        k = t.get("kruskal")
        dunn = t.get("dunn_bonferroni") or {}
        pairs = ", ".join(f"{x} vs {y} p = {dunn[x][y]:.3g}" for i, x in enumerate(dunn) for y in list(dunn)[i + 1:])
        L.append(f"- {_label(key)}: " + (f"H = {k['H']:.2f}, p = {k['p']:.3g}; {pairs}" if k
                                         else f"no test ({t.get('note')})"))
    L += ["", "![curves](figures/curves.png)", ""]
    for name, title in (("zoom_intrinsic", "zoom on intrinsic"), ("final_eaten", "final eaten"),
                        ("eaten_vs_re", "eaten vs Re"), ("setup2_eye", "set-up 2 eye")):
        if (fig_dir / f"{name}.png").exists():
            L += [f"![{title}](figures/{name}.png)", ""]
    L += ["Numbers behind every figure: `scores.csv` (final values per replication), `curves.csv` (the curves' "
          "medians), `stats.json` (tests, findings per variant, mechanisms)."]
    return write_markdown(run_dir, L)

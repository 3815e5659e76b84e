"""What a chapter-4 report sets beside its own run (report_with.toml; issue 15): the same sweep on other
object layouts (a column each in the study-vs-imjax table) and the PEI-mode comparison (models.md §1.4).

Functions here take ``ch4_report.Analysis`` objects (made by its ``analyse``) and return report lines,
stats.json entries or figures; none computes a score of its own.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from imjax import config as cfgmod  # noqa: E402
from imjax.analysis.ch4_scores import names_pei_mode, pooled_scores  # noqa: E402
from imjax.analysis.run_info import save_figure  # noqa: E402
from imjax.analysis.score_plots import FINAL_NOTE, score_bars  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402


def config_differences(cfg, other) -> list[str]:
    """The dotted config keys in which two runs differ (engine settings, which do not change the numbers,
    left out)."""
    a, b = cfgmod.flatten(cfgmod.to_dict(cfg)), cfgmod.flatten(cfgmod.to_dict(other))
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and not k.startswith("engine."))


def layout_note(a, reference) -> str:
    """One line on a layout: its learnable objects, and how its config differs from the reference run's."""
    w = a.run.cfg.world
    objects = ", ".join(f"({x:g}, {y:g})" for x, y in (w.object_centres[t] for t in w.learnable_tasks))
    note = f"`{a.run.run_dir.name}`, learnable objects {objects} (radius {w.object_radius:g})"
    if a is not reference:
        diff = config_differences(reference.run.cfg, a.run.cfg)
        note += "; its config differs from this run's in " + (", ".join(f"`{k}`" for k in diff) if diff else "nothing")
    return note + ";"


def modes_by_predictor(a) -> dict[str, list[str]]:
    """'PEI-TP' -> ['PEI-TP:abs', 'PEI-TP:signed', …]: the conditions of a PEI-mode run per predictor."""
    out: dict[str, list[str]] = {}
    for c in a.conditions:
        if names_pei_mode(c):
            out.setdefault(c.split(":")[0], []).append(c)
    return out


def pei_modes(a) -> list[str]:
    """The PEI modes the conditions of a run name ('PEI-TP:signed' -> 'signed'), in order; [] where none does."""
    return list(dict.fromkeys(c.split(":")[1] for cs in modes_by_predictor(a).values() for c in cs))


def pei_modes_numbers(a) -> dict:
    """Per predictor: each mode's pooled summary, and Kruskal-Wallis with Dunn over its modes."""
    pooled = a.study["pooled_summary"]
    scores = pooled_scores(a.rows, a.conditions)
    return {p: {"summary": {c: pooled[c] for c in cs}, "test": kruskal_dunn({c: scores[c] for c in cs})}
            for p, cs in modes_by_predictor(a).items()}


def figure_pei_modes(a, fig_dir: Path) -> None:
    """Pooled mean trials to 95% ± SD per predictor and PEI mode (RND dotted where present)."""
    groups = modes_by_predictor(a)
    pooled = a.study["pooled_summary"]
    modes = pei_modes(a)
    fig, ax = plt.subplots(figsize=(2.2 * len(groups) + 2, 4.5))
    width = 0.8 / len(modes)
    for j, mode in enumerate(modes):
        cs = [f"{p}:{mode}" for p in groups if f"{p}:{mode}" in pooled]
        x = [list(groups).index(c.split(":")[0]) + (j - (len(modes) - 1) / 2) * width for c in cs]
        score_bars(ax, cs, pooled, a.cap, x, width, label=f"PEI {mode}", color=plt.cm.tab10(j))
    if "RND" in pooled:
        ax.axhline(pooled["RND"]["mean_score"], color="k", ls="--", lw=1, label="RND")
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(list(groups))
    ax.set_ylabel("trials to 95% (every η pooled; cap dotted)")
    ax.set_title("PEI as |progress|, the printed signed formula and its positive part: mean ± SD\n"
                 f"({FINAL_NOTE})", fontsize=10)
    ax.set_ylim(0, 1.25 * a.cap)  # room for the legend above the cap
    ax.legend(fontsize=8, ncol=len(modes) + 1, loc="upper left")
    save_figure(fig, fig_dir / "pei_modes.png", 120)


def pei_modes_lines(a, numbers: dict) -> list[str]:
    """The report section of a PEI-mode run (its figure is figures/pei_modes.png of the reporting run)."""
    cfg = a.run.cfg
    L = ["## The PEI modes (models.md §1.4)", "",
         f"From `{a.run.run_dir.name}`: {len(a.run.table)} replications, {a.cap:,} trials each, every η of "
         f"{list(cfg.predictor.lrs)} pooled ({cfg.replications} replications per η). `abs` is the engine's "
         "default (|progress|); `signed` is the study's printed formula; `positive` its positive part.", "",
         "| predictor | mode | n | mean score | sd | reached 95% | final success |", "|---|---|---|---|---|---|---|"]
    pooled = a.study["pooled_summary"]
    for p, entry in numbers.items():
        for c, s in entry["summary"].items():
            L.append(f"| {p} | {c.split(':')[1]} | {s['n']} | {s['mean_score']:,.0f} | {s['sd_score']:,.0f} | "
                     f"{s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
    if "RND" in pooled:
        s = pooled["RND"]
        L.append(f"| RND (reference) | - | {s['n']} | {s['mean_score']:,.0f} | {s['sd_score']:,.0f} | "
                 f"{s['reached_fraction']:.0%} | {s['mean_final_success']:.3f} |")
    L.append("")
    for p, entry in numbers.items():
        t = entry["test"]
        if not t.get("kruskal"):
            L.append(f"- {p}: no test ({t.get('note')}).")
            continue
        cs = t["groups"]
        pairs = ", ".join(f"{x.split(':')[1]}/{y.split(':')[1]} {t['dunn_bonferroni'][x][y]:.2g}"
                          for i, x in enumerate(cs) for y in cs[i + 1:])
        L.append(f"- {p}: Kruskal-Wallis over the modes H = {t['kruskal']['H']:.1f}, p = {t['kruskal']['p']:.2g}; "
                 f"Dunn (Bonferroni) {pairs}.")
    L += ["", "![PEI modes](figures/pei_modes.png)", ""]
    return L

"""Chapter-5 outputs (models.md §4.4): scores, Kruskal-Wallis DS vs CS, figures, arm table, report.md.

``write_report`` computes the scores once (``Analysis``); each figure is one function of it and
``markdown`` builds report.md. Goals and experts are counted from the metrics and the config
(one goal per sphere; DS experts ``experts_per_arm`` per arm, right arm first).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis import ch5_study, study_table  # noqa: E402
from imjax.analysis.run_info import device_text, figure_lines, output_dirs, save_figure, wall_time_text, write_markdown  # noqa: E402
from imjax.analysis.score_plots import score_boxplot, success_bands  # noqa: E402
from imjax.analysis.scores import censoring_text, system_scores  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402
from imjax.envs.icub_reach import ARM_NAMES, same_side_arm  # noqa: E402
from imjax.robots import icub_arms, icub_eye  # noqa: E402


def learnt_arms(system: str, expert_q_final: np.ndarray, goal_arms, experts_per_arm: int) -> list[str]:
    """Arm used for each goal at the end: DS the expert its selector values most (experts 0 … E-1 right,
    E … 2E-1 left), CS the fixed map goal_arms."""
    if system == "CS":
        return [ARM_NAMES[a] for a in goal_arms]
    return [ARM_NAMES[int(np.argmax(row)) // experts_per_arm] for row in expert_q_final]


class Analysis(NamedTuple):
    run: SavedRun
    cap: int
    n_goals: int
    score: np.ndarray
    final: np.ndarray
    systems: list[str]
    idx: dict[str, list[int]]  # system -> its table rows
    rows: list[dict]  # scores.csv
    summary: dict[str, dict]
    test: dict
    x_trials: np.ndarray
    arm_counts: dict[str, list[dict[str, int]]]  # system -> per goal, its replications using each arm at the end


def analyse(run: SavedRun) -> Analysis:
    cfg, metrics, table = run.cfg, run.metrics, run.table
    tps = cfg.protocol.trials_per_segment
    cap, n_goals, score, final, reached, systems, idx = system_scores(cfg, metrics, table)
    goal_arms = [same_side_arm(c) for c in cfg.world.sphere_centres]
    rows = []
    for i, r in enumerate(table):
        arms = learnt_arms(r["system"], metrics["expert_q"][i, -1], goal_arms, cfg.experts_per_arm)
        rows.append({"system": r["system"], "rep": r["rep"], "score": int(score[i]), "reached": int(reached[i]),
                     "final_success": float(final[i]), **{f"arm_goal{g + 1}": arms[g] for g in range(n_goals)}})
    steps = metrics["trial_steps"]
    summary = {s: {"n": len(idx[s]), "mean_score": float(score[idx[s]].mean()),
                   "median_score": float(np.median(score[idx[s]])), "reached_fraction": float(reached[idx[s]].mean()),
                   "mean_final_success": float(final[idx[s]].mean()),
                   "mean_steps_per_trial": float(steps[idx[s]].mean())} for s in systems}
    arm_counts = {s: [{name: sum(rows[i][f"arm_goal{g + 1}"] == name for i in idx[s]) for name in ARM_NAMES}
                      for g in range(n_goals)] for s in systems}
    return Analysis(run, cap, n_goals, score, final, systems, idx, rows, summary,
                    kruskal_dunn({s: score[idx[s]] for s in systems}), (np.arange(metrics["test_success"].shape[1]) + 1) * tps,
                    arm_counts)


def write_numbers(a: Analysis, run_dir: Path, comparison: list[dict]) -> None:
    """scores.csv (one row per replication) and stats.json (with the study-vs-imjax rows)."""
    io.write_csv(run_dir / "scores.csv", a.rows)
    io.write_json(run_dir / "stats.json", {"criterion": f"first test with mean success over the {a.n_goals} goals >= 0.95",
                                           "cap": a.cap, "summary": a.summary, "kruskal_wallis": a.test,
                                           "study_vs_imjax": comparison})


def partial_text(a: Analysis) -> str:
    """' (partial: 6,500 of 20,000 trials)' for a run not yet at its last trial, else ''."""
    trials = a.run.cfg.protocol.trials
    return f" (partial: {a.cap:,} of {trials:,} trials)" if a.cap < trials else ""


def spheres_text(a: Analysis) -> str:
    """'(-0.27, 0.05, 0.3), (-0.3, 0.05, 0.12), …': the run's sphere centres (m)."""
    return ", ".join(f"({x:g}, {y:g}, {z:g})" for x, y, z in a.run.cfg.world.sphere_centres)


def layout_note(a: Analysis) -> str:
    return f"`{a.run.run_dir.name}`{partial_text(a)}, spheres at {spheres_text(a)} m;"


def study_table_lines(by_layout: dict[str, Analysis], comparison: list[dict]) -> list[str]:
    return ["## The study vs imjax", "",
            "One row per finding of the study (docs/study_results.md). How each verdict is decided: "
            "`imjax/analysis/ch5_study.py`; the rows are in stats.json, `study_vs_imjax`.", "",
            *study_table.markdown(comparison, {k: layout_note(x) for k, x in by_layout.items()})]


def goal_labels(a: Analysis, system: str) -> list[str]:
    """'goal 1 (R side; arm R 16 / L 4)': each goal's sphere side, and the arms the system's replications
    use for it at the end."""
    out = []
    for g, (centre, counts) in enumerate(zip(a.run.cfg.world.sphere_centres, a.arm_counts[system])):
        side = ARM_NAMES[same_side_arm(centre)][0].upper()
        out.append(f"goal {g + 1} ({side} side; arm R {counts['right']} / L {counts['left']})")
    return out


def success_panel(ax, a: Analysis, system: str, title_prefix: str = "") -> None:
    """One system's test success per goal (median, IQR shaded; each goal with its side and arms) and the mean."""
    success_bands(ax, a.x_trials, a.run.metrics["test_success"][a.idx[system]], goal_labels(a, system),
                  "mean over goals and replications")
    ax.set_title(f"{title_prefix}{system}: test success ({len(a.idx[system])} replications)")
    ax.legend(fontsize=7, loc="best")


def figure_test_success(a: Analysis, fig_dir: Path) -> None:
    """Test success per goal (median over replications, interquartile range shaded) and the mean over goals
    and replications, vs trials, one panel per system; each goal labelled with its side and its arms."""
    fig, axes = plt.subplots(1, len(a.systems), figsize=(6.5 * len(a.systems), 4.6), sharey=True, squeeze=False)
    for ax, s in zip(axes[0], a.systems):
        success_panel(ax, a, s)
    axes[0][0].set_ylabel("test success (median, IQR shaded)")
    save_figure(fig, fig_dir / "test_success.png")


def score_panel(ax, a: Analysis, title_prefix: str = "") -> None:
    """Box plots of the scores with every replication's score jittered sideways; Kruskal-Wallis p."""
    score_boxplot(ax, a.systems, [a.score[a.idx[s]] for s in a.systems], a.cap,
                  [[a.rows[i]["reached"] for i in a.idx[s]] for s in a.systems])
    ax.set_ylabel(f"trials to 95% (never: {a.cap:,})")
    p = a.test["kruskal"]["p"] if a.test.get("kruskal") else float("nan")
    test = "no test (all scores identical)" if not np.isfinite(p) else f"Kruskal-Wallis p = {p:.3g}"
    ax.set_title(f"{title_prefix}score\n{test}" if title_prefix else f"score; {test}")


def figure_score_boxplot(a: Analysis, fig_dir: Path) -> None:
    fig, ax = plt.subplots(figsize=(5, 4.2))
    score_panel(ax, a)
    save_figure(fig, fig_dir / "score_boxplot.png")


def figure_expert_selection_goal1(a: Analysis, fig_dir: Path) -> str:
    """The expert selected for goal 1 in the first DS replication (its first 1,000 selections); returns
    the caption's numbers."""
    per_arm = a.run.cfg.experts_per_arm
    i = a.idx["DS"][0]
    goals = a.run.metrics["trial_goal"][i].reshape(-1)
    experts = a.run.metrics["trial_expert"][i].reshape(-1)
    sel = experts[goals == 0][:1000]
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.scatter(np.arange(len(sel)), sel + 1, s=4)
    ax.set_yticks(range(1, 2 * per_arm + 1))
    ax.axhline(per_arm + 0.5, color="gray", ls=":")
    ax.set_xlabel("selection of goal 1")
    ax.set_ylabel(f"expert (1-{per_arm} right, {per_arm + 1}-{2 * per_arm} left)")
    ax.set_title("DS replication 0: expert selected for goal 1")
    save_figure(fig, fig_dir / "expert_selection_goal1.png")
    return f"{len(sel)} selections shown; last 100: expert counts " + str(
        {int(e) + 1: int((sel[-100:] == e).sum()) for e in np.unique(sel[-100:])})


def arm_panel(ax, a: Analysis, title: str = "Arm used for each sphere at the end of training") -> None:
    """Which arm each system uses for each sphere at the end (as the study's fig. 5.5): per goal, the
    replications using the right and the left arm, stacked, one bar per system; each goal's side named."""
    labels = [f"goal {g + 1}\n({ARM_NAMES[same_side_arm(c)]} side)" for g, c in enumerate(a.run.cfg.world.sphere_centres)]
    width = 0.8 / len(a.systems)
    for k, s in enumerate(a.systems):
        x = np.arange(a.n_goals) + (k - (len(a.systems) - 1) / 2) * width
        right = np.array([c["right"] for c in a.arm_counts[s]])
        left = np.array([c["left"] for c in a.arm_counts[s]])
        ax.bar(x, right, width, color="tab:orange", edgecolor="k", label="right arm" if k == 0 else None)
        ax.bar(x, left, width, bottom=right, color="tab:blue", edgecolor="k", label="left arm" if k == 0 else None)
        for xi in x:
            ax.annotate(s, (xi, len(a.idx[s])), xytext=(0, 3), textcoords="offset points", ha="center", va="bottom",
                        fontsize=8)
    ax.set_xticks(range(a.n_goals))
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_ylabel("replications")
    ax.yaxis.set_major_locator(plt.MaxNLocator(integer=True))
    ax.set_ylim(0, 1.35 * max(len(v) for v in a.idx.values()) + 1)  # room for the legend above the system labels
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="upper right", ncol=2)


def figure_arm_per_sphere(a: Analysis, fig_dir: Path) -> None:
    fig, ax = plt.subplots(figsize=(1.8 * a.n_goals + 2.5, 4.2))
    arm_panel(ax, a)
    save_figure(fig, fig_dir / "arm_per_sphere.png")


def figures_layouts(by_layout: dict[str, Analysis], fig_dir: Path) -> None:
    """Issue 16's side-by-side figures, one panel (row) per layout: layouts_score_boxplot.png,
    layouts_arm_per_sphere.png and layouts_test_success.png (a row per layout, a column per system)."""
    n = len(by_layout)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 4.2), squeeze=False, layout="constrained")
    for ax, (label, a) in zip(axes[0], by_layout.items()):
        score_panel(ax, a, f"layout {label}: ")
    save_figure(fig, fig_dir / "layouts_score_boxplot.png", tight=False)
    width = 1.2 * max(a.n_goals for a in by_layout.values()) + 2.0
    fig, axes = plt.subplots(1, n, figsize=(width * n, 4.2), squeeze=False, layout="constrained")
    for ax, (label, a) in zip(axes[0], by_layout.items()):
        arm_panel(ax, a, f"layout {label}: arm used for each sphere at the end")
    save_figure(fig, fig_dir / "layouts_arm_per_sphere.png", tight=False)
    cols = max(len(a.systems) for a in by_layout.values())
    fig, axes = plt.subplots(n, cols, figsize=(6.5 * cols, 4.4 * n), sharey=True, squeeze=False, layout="constrained")
    for row, (label, a) in zip(axes, by_layout.items()):
        for ax, s in zip(row, a.systems):
            success_panel(ax, a, s, f"layout {label}, ")
        row[0].set_ylabel("test success (median, IQR shaded)")
        for ax in row[len(a.systems):]:
            ax.set_axis_off()
    save_figure(fig, fig_dir / "layouts_test_success.png", tight=False)


def layouts_lines(by_layout: dict[str, Analysis]) -> list[str]:
    """Issue 16's side-by-side section: per layout and system, the scores, Kruskal-Wallis and the spheres
    reached mostly with the opposite arm; then the layouts' figures."""
    L = ["## The layouts side by side", "",
         "The same protocol on each sphere layout of the report (report_with.toml). A sphere's side is the sign "
         "of its y (the robot's right: y > 0); the opposite arm is the other side's.", "",
         "| layout | spheres (m) | system | n | mean score | median | reached 95% | final success | "
         "Kruskal-Wallis DS vs CS | spheres reached mostly with the opposite arm |", "|---" * 10 + "|"]
    for label, a in by_layout.items():
        spheres = spheres_text(a)
        kw = a.test.get("kruskal")
        kw_text = f"H = {kw['H']:.2f}, p = {kw['p']:.3g}" if kw else a.test.get("note", "")
        for k, s in enumerate(a.systems):
            m, opp = a.summary[s], [c["goal"] for c in ch5_study.arm_choice(a, s) if c["mostly_opposite"]]
            L.append(f"| {label + partial_text(a) if k == 0 else ''} | {spheres if k == 0 else ''} | {s} | {m['n']} | "
                     f"{m['mean_score']:,.0f} | {m['median_score']:,.0f} | {m['reached_fraction']:.0%} | "
                     f"{m['mean_final_success']:.2f} | {kw_text if k == 0 else ''} | "
                     f"{len(opp)} of {a.n_goals}" + (f" (goals {', '.join(map(str, opp))})" if opp else "") + " |")
    return L + [""]


def figure_steps_per_trial(a: Analysis, fig_dir: Path) -> None:
    """Mean steps per training trial over training, per system."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for s in a.systems:
        ax.plot(a.x_trials, a.run.metrics["trial_steps"][a.idx[s]].mean(axis=(0, 2)), label=s)
    ax.set_xlabel("trials")
    ax.set_ylabel("mean steps per training trial")
    ax.legend()
    save_figure(fig, fig_dir / "steps_per_trial.png")


def eye_view_text(centres, radius: float) -> str:
    """'spheres 1 and 3 whole in view; 2 and 4 below it': where the right eye at neck zero sees each sphere
    (robots/icub_eye.sphere_views), as the caption of the scene render."""
    views = icub_eye.sphere_views(icub_arms.load_model(), centres, radius)
    words = {"whole": "whole in view", "cut": "cut by the image's edge", "behind": "behind the eye"}
    parts = []
    for view in dict.fromkeys(views):
        numbers = [str(i + 1) for i, v in enumerate(views) if v == view]
        listed = numbers[0] if len(numbers) == 1 else ", ".join(numbers[:-1]) + " and " + numbers[-1]
        parts.append(f"{'sphere' if len(numbers) == 1 else 'spheres'} {listed} {words.get(view, f'{view} it')}")
    return "; ".join(parts)


LAYOUT_CAPTIONS = [
    ("layouts_score_boxplot.png", "Scores per system on each layout, with each layout's Kruskal-Wallis p."),
    ("layouts_arm_per_sphere.png", "The arm each system uses for each sphere at the end, per layout (the study's fig. 5.5)."),
    ("layouts_test_success.png", "Test success per goal (median, IQR shaded; each goal with its side and the arms used "
                                 "for it at the end) and the mean, vs trials: a row per layout, a column per system.")]


def markdown(a: Analysis, fig_dir: Path, history_note: str, table_lines: list[str],
             by_layout: dict[str, Analysis] | None = None) -> list[str]:
    cfg, manifest, tps = a.run.cfg, a.run.manifest, a.run.cfg.protocol.trials_per_segment
    goals = range(1, a.n_goals + 1)
    L = ["# Chapter 5: decoupled (DS) vs coupled (CS) goal and expert selection on the iCub", "",
         f"{len(a.run.table)} replications, {a.cap:,} trials each (of {cfg.protocol.trials:,}), test every {tps} trials "
         f"({cfg.protocol.test_trials_per_goal} test trials per goal, learning off). Backend: `{cfg.world.backend}`. "
         f"Device: {device_text(manifest)}. {wall_time_text(manifest)} Git commit {manifest.get('git_commit')}.", ""]
    if a.cap < cfg.protocol.trials:
        L += [f"**Partial run: {a.cap:,} of {cfg.protocol.trials:,} trials.**", ""]
    L += table_lines
    if by_layout and len(by_layout) > 1:
        L += layouts_lines(by_layout) + figure_lines(fig_dir, LAYOUT_CAPTIONS)
    L += [f"## Scores (first test with mean success over the {a.n_goals} goals ≥ 95%)", "",
          censoring_text(a.cap, "the Kruskal-Wallis test (ties at the cap)"), "",
          "| system | n | mean score | median | reached 95% | final success | steps/trial |", "|---|---|---|---|---|---|---|"]
    for s in a.systems:
        m = a.summary[s]
        L.append(f"| {s} | {m['n']} | {m['mean_score']:,.0f} | {m['median_score']:,.0f} | {m['reached_fraction']:.0%} | "
                 f"{m['mean_final_success']:.2f} | {m['mean_steps_per_trial']:.1f} |")
    kw = a.test.get("kruskal")
    L += ["", "Kruskal-Wallis DS vs CS: " + (f"H = {kw['H']:.3f}, p = {kw['p']:.4g}" if kw else a.test.get("note", "")), "",
          "## Arm used for each sphere at the end (DS: the expert its selector values most)", "",
          "| system | rep | " + " | ".join(f"goal {g}" for g in goals) + " |", "|---|---|" + "---|" * a.n_goals]
    for r in a.rows:
        L.append(f"| {r['system']} | {r['rep']} | " + " | ".join(r[f"arm_goal{g}"] for g in goals) + " |")

    def arm_counts(system):  # "goal 1 16/4, ..." (right/left) over the system's replications
        return ", ".join(f"goal {g} " + "/".join(str(c[name]) for name in ARM_NAMES)
                         for g, c in zip(goals, a.arm_counts[system]))

    L += ["", "Right arm / left arm per goal: " + "; ".join(f"{s} {arm_counts(s)}" for s in a.systems) + ".", "",
          "## Figures", ""]
    captions = [("test_success.png", "Test success per goal (median over replications, interquartile range shaded; each "
                                     "goal with its sphere's side and the arms used for it at the end) and the mean over "
                                     "goals and replications, vs trials."),
                ("score_boxplot.png", "Scores per system (the table above)."),
                ("expert_selection_goal1.png", f"Expert selected for goal 1 over training: {history_note}."),
                ("steps_per_trial.png", "Mean steps per training trial (numbers: stats.json)."),
                ("arm_per_sphere.png", "The arm each system uses for each sphere at the end (the table above), as "
                                       "the study's fig. 5.5."),
                ("scene_eye.png", "The scene from the right-eye camera (neck at zero, 57° vertical field of view): "
                                  + (eye_view_text(cfg.world.sphere_centres, cfg.world.sphere_radius)
                                     if (fig_dir / "scene_eye.png").exists() else "") + "."),
                ("scene_outside.png", f"The scene from outside, both arms at mid-range: the {a.n_goals} spheres "
                                      f"(radius {cfg.world.sphere_radius * 100:g} cm).")]
    return L + figure_lines(fig_dir, captions)


def write_report(run: SavedRun) -> str:
    """Every output of a chapter-5 run directory; returns report.md's text."""
    run_dir, fig_dir = output_dirs(run)
    a = analyse(run)
    by_layout = study_table.by_layout(a, analyse)
    comparison = study_table.compare(ch5_study.FINDINGS, by_layout)
    write_numbers(a, run_dir, comparison)
    figure_test_success(a, fig_dir)
    figure_score_boxplot(a, fig_dir)
    history_note = figure_expert_selection_goal1(a, fig_dir) if "DS" in a.systems else "no DS replication"
    figure_steps_per_trial(a, fig_dir)
    figure_arm_per_sphere(a, fig_dir)
    if len(by_layout) > 1:
        figures_layouts(by_layout, fig_dir)
    return write_markdown(run_dir, markdown(a, fig_dir, history_note, study_table_lines(by_layout, comparison), by_layout))

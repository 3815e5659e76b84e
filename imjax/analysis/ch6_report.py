"""Chapter-6 outputs (models.md §5.5): scores, one-way ANOVA and Tukey HSD, the goal-formation and
goal-matching figures, per-sphere success, unit-to-sphere association maps, the arm table, report.md.

``analyse`` reads a run once; each figure is one function of its ``Analysis``; ``markdown`` builds
report.md. One module serves the three experiments: they differ only in their systems and spheres
(the config says which). System settings (goal units, experts per arm) come from
systems/grail.SYSTEMS through the saved config's system names.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from imjax.analysis import study_table  # noqa: E402
from imjax.analysis.ch6_study import FINDINGS, first_goals, sphere_events  # noqa: E402
from imjax.analysis.run_info import (  # noqa: E402
    device_text,
    figure_lines,
    git_commit_text,
    output_dirs,
    save_figure,
    wall_time_text,
    write_markdown,
)
from imjax.analysis.score_plots import score_boxplot, success_bands  # noqa: E402
from imjax.analysis.scores import censoring_text, system_scores  # noqa: E402
from imjax.core.goal_formation import FORMATION_THRESHOLD, MAP_WEIGHT, MATCH_THRESHOLD  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.engine.store import SavedRun  # noqa: E402
from imjax.envs.icub_reach import ARM_NAMES, same_side_arm  # noqa: E402
from imjax.systems.grail import SWAPPED, SYSTEMS, group_spec, system_variant  # noqa: E402

NONE = "none"  # no goal for the sphere (GRAIL) at the end


def anova_tukey(groups: dict[str, np.ndarray]) -> dict:
    """One-way ANOVA over the groups, then Tukey's HSD for every pair (§5.5 [D]: scipy.stats)."""
    names = [n for n in groups if len(groups[n])]
    samples = [np.asarray(groups[n], float) for n in names]
    if len(names) < 2:
        return {"groups": names, "anova": None, "tukey_hsd": None, "note": "fewer than two groups: no test"}
    if all(np.all(s == samples[0][0]) for s in samples):
        return {"groups": names, "anova": None, "tukey_hsd": None, "note": "all values identical"}
    f, p = stats.f_oneway(*samples)
    t = stats.tukey_hsd(*samples)
    df = [len(names) - 1, sum(map(len, samples)) - len(names)]
    return {"groups": names, "anova": {"F": float(f), "p": float(p), "df": df},
            "tukey_hsd": {a: {b: float(t.pvalue[i, j]) for j, b in enumerate(names)} for i, a in enumerate(names)}}


def sphere_goal(system: str, test_goal: np.ndarray, n_spheres: int) -> np.ndarray:
    """[n_spheres] the goal unit a test of each sphere selects (−1: none): DS/CS the sphere's own."""
    return np.asarray(test_goal[:n_spheres]) if SYSTEMS[system].events else np.arange(n_spheres)


def learnt_arms(system: str, expert_q: np.ndarray, test_goal: np.ndarray, spec) -> list[str]:
    """The arm used for each sphere at the end: CS its fixed side; DS and GRAIL the expert that the
    sphere's goal's selector values most among the system's experts (grail.system_variant of the run's
    group_spec), GRAIL "none" where no goal is formed for the sphere."""
    if not SYSTEMS[system].decoupled:
        return [ARM_NAMES[a] for a in spec.goal_arms]
    v = system_variant(spec, system)
    out = []
    for g in sphere_goal(system, test_goal, len(spec.goal_arms)):
        best = int(np.argmax(np.where(v.expert_mask, expert_q[g], -np.inf)))
        out.append(NONE if g < 0 else ARM_NAMES[int(v.expert_arms[best])])
    return out


def unit_matches(formed: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """[n_units, n_spheres]: formed goal unit u matches sphere s's event (ER-M peak > 0.95, §5.3)."""
    return formed[:, None] & (peaks > MATCH_THRESHOLD)


def associations(formed: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """[n_units] the sphere each formed goal unit is associated with: the sphere whose event it matches
    (ER-M peak > 0.95, §5.3) with the highest peak; −1 for a unit not formed or matching none."""
    match = unit_matches(formed, peaks)
    return np.where(match.any(axis=1), np.argmax(np.where(match, peaks, -np.inf), axis=1), -1)


def matching_spheres(formed: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """[n_spheres] whether some formed goal unit matches each sphere's event (ER-M peak > 0.95, §5.3): the
    spheres a test can select a goal for. One unit may match two spheres (associations keeps its best)."""
    return unit_matches(formed, peaks).any(axis=0)


def goal_selection_shares(trial_goal: np.ndarray, unit_sphere: np.ndarray, n_spheres: int) -> np.ndarray:
    """[segments, n_spheres + 1]: per segment, the share of training trials whose selected goal unit is
    associated (at the run's end, associations) with each sphere, and last the share of the others (a unit
    matching no sphere, or none formed). trial_goal [segments, trials]: −1 where no goal was selected."""
    sphere = np.where(trial_goal >= 0, unit_sphere[np.clip(trial_goal, 0, len(unit_sphere) - 1)], -1)
    sphere = np.where(sphere >= 0, sphere, n_spheres)
    return np.stack([(sphere == k).mean(axis=1) for k in range(n_spheres + 1)], axis=1)


EXPERT_FLOOR = 0.05  # an expert "used" for a goal: it took at least this share of the goal's trials


def expert_concentration(trial_goal: np.ndarray, trial_expert: np.ndarray) -> tuple[float, float]:
    """(mean over the goals selected in these trials of the share of a goal's trials that its most-selected
    expert took, mean number of experts taking ≥ EXPERT_FLOOR of them): how far the expert selector (§5.3)
    has settled each goal on one expert. CS's coupled goal and expert: 1.0 and 1."""
    goals, experts = trial_goal.reshape(-1), trial_expert.reshape(-1)
    tops, used = [], []
    for g in np.unique(goals[goals >= 0]):
        counts = np.bincount(experts[goals == g])
        tops.append(counts.max() / counts.sum())
        used.append(int((counts >= EXPERT_FLOOR * counts.sum()).sum()))
    return (float(np.mean(tops)), float(np.mean(used))) if tops else (float("nan"), float("nan"))


def head_segments(n_segments: int) -> slice:
    """The first tenth of a run's segments (at least one), as tail_segments the last."""
    return slice(0, max(n_segments // 10, 1))


def tail_segments(n_segments: int) -> slice:
    """The last tenth of a run's segments (at least one): where the report reads its end-of-training shares."""
    return slice(n_segments - max(n_segments // 10, 1), n_segments)


class Analysis(NamedTuple):
    run: SavedRun
    cap: int
    n_spheres: int
    score: np.ndarray
    final: np.ndarray
    systems: list[str]
    idx: dict[str, list[int]]
    rows: list[dict]
    summary: dict[str, dict]
    test: dict
    x_trials: np.ndarray
    arm_counts: dict[str, list[dict[str, int]]]  # system -> per sphere, replications per arm (and none)
    units: dict[str, np.ndarray]  # GRAIL system -> [reps, n_units] sphere of each unit at the end (−1 none)
    matching: dict[str, np.ndarray]  # GRAIL system -> [reps, n_spheres] some formed unit matches the sphere's event
    selection: dict[str, np.ndarray]  # GRAIL system -> [reps, segments, n_spheres + 1] training trials' goal shares


def scored_spheres(cfg) -> list[int]:
    """The spheres the score averages over: all but those that light only on their first K touches. [D]
    §5.5 expects no goal for such a sphere (exp. 3's third), so a test of it scores 0 by design and the
    mean over every sphere could never reach 95%; its success is still reported, sphere by sphere."""
    return [k for k, limit in enumerate(cfg.world.schedule().light_limit) if not limit]


def sphere_numbers(spheres) -> str:
    """'1, 2': sphere indices as the report numbers them (from 1)."""
    return ", ".join(str(k + 1) for k in spheres)


def criterion_text(cfg) -> str:
    """The score's criterion in words (scored_spheres)."""
    scored, n = scored_spheres(cfg), len(cfg.world.sphere_centres)
    if len(scored) == n:
        return f"first test with mean success over the {n} spheres ≥ 95%"
    limits = cfg.world.schedule().light_limit
    left = [f"sphere {k + 1}, which lights only on its first {limits[k]} touches" for k in range(n) if k not in scored]
    return (f"first test with mean success over spheres {sphere_numbers(scored)} ≥ 95%; not "
            f"{'; not '.join(left)} (§5.5 expects no goal for it)")


def analyse(run: SavedRun) -> Analysis:
    cfg, m, table = run.cfg, run.metrics, run.table
    tps = cfg.protocol.trials_per_segment
    cap, n_spheres, score, final, reached, systems, idx = system_scores(cfg, m, table, scored_spheres(cfg))
    spec = group_spec(cfg.systems + cfg.shapes_of, cfg.world.sphere_centres, cfg.protocol.max_steps,
                      cfg.learning.pei_window)  # the run's shapes (experiments/ch6.group_spec)
    test_goal = m.get("sphere_test_goal", np.zeros(m["test_success"].shape, np.int32))
    rows = []
    for i, r in enumerate(table):
        arms = learnt_arms(r["system"], m["expert_q"][i, -1], test_goal[i, -1], spec)
        goals = sphere_goal(r["system"], test_goal[i, -1], n_spheres)
        rows.append({"system": r["system"], "rep": r["rep"], "score": int(score[i]), "reached": int(reached[i]),
                     "final_success": float(final[i]),
                     **{f"success_sphere{s + 1}": float(m["test_success"][i, -1, s]) for s in range(n_spheres)},
                     **{f"arm_sphere{s + 1}": arms[s] for s in range(n_spheres)},
                     **{f"goal_sphere{s + 1}": int(goals[s]) for s in range(n_spheres)}})
    summary = {}
    for s in systems:
        k = idx[s]
        summary[s] = {"n": len(k), "mean_score": float(score[k].mean()), "median_score": float(np.median(score[k])),
                      "reached_fraction": float(reached[k].mean()), "mean_final_success": float(final[k].mean()),
                      "final_success_per_sphere": m["test_success"][k, -1].mean(axis=0).round(4).tolist(),
                      "mean_steps_per_trial": float(m["trial_steps"][k].mean())}
        for part, seg in (("first", head_segments(m["trial_goal"].shape[1])),
                          ("last", tail_segments(m["trial_goal"].shape[1]))):
            spread = np.array([expert_concentration(m["trial_goal"][i, seg], m["trial_expert"][i, seg]) for i in k])
            summary[s][f"expert_selection_{part}_tenth"] = {
                "top_expert_share": round(float(spread[:, 0].mean()), 4),
                "experts_used": round(float(spread[:, 1].mean()), 2),
                "training_success": round(float(m["trial_success"][k, seg].mean()), 4)}
        if SYSTEMS[s].events:
            summary[s]["formed_goals_at_end"] = float(m["goal_formed"][k, -1, : SYSTEMS[s].goal_units].sum(axis=1).mean())
    arm_counts = {s: [{name: sum(rows[i][f"arm_sphere{g + 1}"] == name for i in idx[s]) for name in (*ARM_NAMES, NONE)}
                      for g in range(n_spheres)] for s in systems}
    units, matching, selection = {}, {}, {}
    for s in [g for g in systems if SYSTEMS[g].events]:  # each GRAIL replication's goal units at the end
        ends = [(m["goal_formed"][i, -1, : SYSTEMS[s].goal_units], m["goal_erm_peak"][i, -1, : SYSTEMS[s].goal_units])
                for i in idx[s]]
        units[s] = np.stack([associations(f, p) for f, p in ends])
        matching[s] = np.stack([matching_spheres(f, p) for f, p in ends])
        selection[s] = np.stack([goal_selection_shares(m["trial_goal"][i], units[s][n], n_spheres)
                                 for n, i in enumerate(idx[s])])
        tail = tail_segments(selection[s].shape[1])
        summary[s]["last_training_goal_shares"] = selection[s][:, tail].mean(axis=(0, 1)).round(4).tolist()
    return Analysis(run, cap, n_spheres, score, final, systems, idx, rows, summary,
                    anova_tukey({s: score[idx[s]] for s in systems}),
                    (np.arange(m["test_success"].shape[1]) + 1) * tps, arm_counts, units, matching, selection)


def sphere_labels(cfg) -> list[str]:
    """'sphere 1 (right side)' plus what its schedule does (§5.5 exps 2-3), as configured (a counterbalanced pair's
    labels say so)."""
    sch = cfg.world.schedule()
    out = []
    for k, c in enumerate(cfg.world.sphere_centres):
        notes = [f"{ARM_NAMES[same_side_arm(c)]} side"]
        if sch.appears_at[k]:
            notes.append(f"appears at {sch.appears_at[k]:,}")
        if sch.active_from[k]:
            notes.append(f"lights from {sch.active_from[k]:,}")
        if sch.light_probability[k] < 1:
            notes.append(f"lights with p = {sch.light_probability[k]:g}")
        if sch.light_limit[k]:
            notes.append(f"lights on its first {sch.light_limit[k]} touches")
        if k in cfg.world.counterbalance:  # §5.5 exp. 3: the pair trades roles in the odd-numbered replications
            other = [j for j in cfg.world.counterbalance if j != k][0]
            notes.append(f"roles traded with sphere {other + 1} in odd replications")
        out.append(f"sphere {k + 1} ({', '.join(notes)})")
    return out


def schedule_changes(cfg) -> list[tuple[int, str]]:
    """(trial, 'sphere 3 lights') for each sphere that starts lighting or appears after trial 0 (§5.5 exp. 2)."""
    sch = cfg.world.schedule()
    out = [(t, f"sphere {k + 1} appears") for k, t in enumerate(sch.appears_at) if t]
    out += [(t, f"sphere {k + 1} lights") for k, t in enumerate(sch.active_from) if t]
    return sorted(out)


SCHEDULE_TITLE_PAD = 24  # points: a panel title above mark_schedule's two-line labels


def mark_schedule(ax, cfg, last_trial: int) -> float:
    """A dashed vertical line where the spheres' schedule changes the world (up to last_trial: a partial
    run's axis stays its own), labelled in two lines above the axes, clear of the curves; returns the pad
    (points) a panel title needs above the labels (its default where there is none)."""
    changes = [c for c in schedule_changes(cfg) if c[0] <= last_trial]
    for t, label in changes:
        ax.axvline(t, color="gray", ls="--", lw=0.8)
        ax.text(t, 1.01, label.replace(" ", "\n", 1).replace(" ", "\u00a0"), transform=ax.get_xaxis_transform(),
                ha="center", va="bottom", fontsize=7, color="dimgray", linespacing=1.0)
    return SCHEDULE_TITLE_PAD if changes else plt.rcParams["axes.titlepad"]


def system_panels(n: int, panel_height: float, extra_height: float, min_width: float = 0.0):
    """A grid of one panel per system, three a row, sharing the y axis: (fig, axes, cols, rows)."""
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(max(5.6 * cols, min_width), panel_height * rows + extra_height),
                             sharey=True, squeeze=False)
    return fig, axes, cols, rows


LEGEND_INCHES_PER_CHAR, LEGEND_HANDLE_INCHES = 0.065, 0.7  # a legend entry's width at fontsize 8, about


def close_system_panels(fig, axes, used: int, ylabel: str, wide_ncol: int) -> int:
    """The y label on the left column, unused panels hidden, the first panel's legend below them all (one
    panel: two columns, so that it fits the width); returns the legend's rows."""
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    for ax in list(axes.flat)[used:]:
        ax.axis("off")
    handles, names = axes.flat[0].get_legend_handles_labels()
    fits = int(fig.get_figwidth() / (LEGEND_INCHES_PER_CHAR * max(map(len, names)) + LEGEND_HANDLE_INCHES))
    ncol = max(1, min(len(names), wide_ncol if axes.shape[1] > 1 else 2, fits))  # long labels: fewer columns
    fig.legend(handles, names, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    return -(-len(names) // ncol)


def figure_test_success(a: Analysis, fig_dir: Path) -> None:
    """Test success per sphere (median over replications, interquartile range shaded) and the mean over
    spheres and replications, vs trials, one panel per system (§5.5: per-goal success vs trials)."""
    labels = sphere_labels(a.run.cfg)
    fig, axes, cols, rows = system_panels(len(a.systems), 3.9, 0.6)
    scored = scored_spheres(a.run.cfg)
    every = len(scored) == a.n_spheres
    mean_label = "mean" if every else f"mean of spheres {sphere_numbers(scored)} (scored)"
    for ax, s in zip(axes.flat, a.systems):
        success_bands(ax, a.x_trials, a.run.metrics["test_success"][a.idx[s]], labels, mean_label,
                      None if every else scored)
        pad = mark_schedule(ax, a.run.cfg, a.x_trials[-1])
        ax.set_title(f"{s} ({len(a.idx[s])} replications)", fontsize=10, pad=pad)
    legend_rows = close_system_panels(fig, axes, len(a.systems), "test success", 5)
    fig.suptitle("Test success per sphere (median over replications, IQR shaded)", fontsize=11)
    fig.tight_layout(rect=(0, 0.035 * legend_rows / rows + 0.045, 1, 0.97))
    save_figure(fig, fig_dir / "test_success.png", tight=False)


def figure_score_boxplot(a: Analysis, fig_dir: Path) -> None:
    """Box plots of the scores with every replication's score jittered sideways; ANOVA's p in the title."""
    fig, ax = plt.subplots(figsize=(1.2 * len(a.systems) + 2.5, 4.2))
    score_boxplot(ax, a.systems, [a.score[a.idx[s]] for s in a.systems], a.cap,
                  [[a.rows[i]["reached"] for i in a.idx[s]] for s in a.systems])
    ax.set_ylim(0, max(ax.get_ylim()[1], 1.06 * a.score.max()))  # the top box and points clear of the frame
    for t, label in schedule_changes(a.run.cfg):  # exp. 2: no score can come before sphere 4 appears
        if t <= a.cap:
            ax.axhline(t, color="gray", ls="--", lw=0.8)
            ax.text(0.02, t, f" {label}", transform=ax.get_yaxis_transform(), va="bottom", fontsize=7, color="dimgray")
    ax.set_ylabel(f"trials to 95% mean test success (never: {a.cap:,})")
    an = a.test.get("anova")
    ax.set_title(f"score; one-way ANOVA p = {an['p']:.3g}" if an else f"score ({a.test.get('note', 'no test')})",
                 fontsize=10)
    ax.tick_params(axis="x", labelsize=8)
    save_figure(fig, fig_dir / "score_boxplot.png")


def presentations(m: dict, i: int, sphere: int) -> np.ndarray:
    """The ER-M activation from IR-V (the winner's v over the event's pixels, after learning) at each
    presentation of `sphere`'s event in replication i's training, in order."""
    return m["trial_erm_from_irv"][i].reshape(-1)[sphere_events(m, i, sphere)]


def figure_goal_formation(a: Analysis, fig_dir: Path, system: str) -> str:
    """§5.5's goal-formation figure from the first replication of `system`: per sphere, across the
    presentations of its event, the ER-M activation from IR-V, from vision (0.7 × the binary map) and
    their sum, with the formation (0.25) and matching (0.95) thresholds. Returns the caption's numbers."""
    m, i = a.run.metrics, a.idx[system][0]
    fig, axes = plt.subplots(1, a.n_spheres, figsize=(3.6 * a.n_spheres, 3.6), sharey=True, squeeze=False)
    notes = []
    for s, ax in enumerate(axes[0]):
        v = presentations(m, i, s)[:120]
        k = np.arange(1, v.size + 1)
        ax.plot(k, v, color="tab:blue", label="from IR-V (v)")
        ax.plot(k, np.full(v.size, MAP_WEIGHT), color="tab:green", label=f"from vision ({MAP_WEIGHT:g} × map)")
        ax.plot(k, v + MAP_WEIGHT, color="k", label="total")
        ax.axhline(FORMATION_THRESHOLD, color="tab:blue", ls=":", lw=1, label=f"formation {FORMATION_THRESHOLD:g}")
        ax.axhline(MATCH_THRESHOLD, color="k", ls=":", lw=1, label=f"matching {MATCH_THRESHOLD:g}")
        crossed = np.flatnonzero(v >= FORMATION_THRESHOLD)
        first = int(crossed[0]) + 1 if crossed.size else None
        if first:
            ax.axvline(first, color="gray", lw=0.6)
        notes.append(f"sphere {s + 1}: {presentations(m, i, s).size} presentations, formed at "
                     + (f"presentation {first}" if first else "none of them"))
        ax.set_title(f"sphere {s + 1}" + (f": formed at {first}" if first else ": not formed"), fontsize=9)
        ax.set_xlabel("presentation of the sphere's event")
        ax.set_ylim(0, 1.1)
    axes[0][0].set_ylabel("largest ER-M activation on the event's pixels")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(f"Goal formation, {system} replication {a.run.table[i]['rep']}", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    save_figure(fig, fig_dir / "goal_formation.png", tight=False)
    return "; ".join(notes)


def figure_goal_matching(a: Analysis, fig_dir: Path, system: str) -> None:
    """The mismatch example: at the end of the first replication of `system`, the largest ER-M activation
    when goal unit g is selected and sphere s lights up (v_g + 0.7 × s's map); above 0.95 the goal is
    matched (§5.3), so a goal matches its own sphere's event and not another's."""
    m, i = a.run.metrics, a.idx[system][0]
    n = SYSTEMS[system].goal_units
    peaks, formed = m["goal_erm_peak"][i, -1, :n], m["goal_formed"][i, -1, :n]
    fig, ax = plt.subplots(figsize=(1.1 * a.n_spheres + 2.8, 0.42 * n + 1.6))
    im = ax.imshow(peaks, cmap="viridis", vmin=MAP_WEIGHT, vmax=1.0, aspect="auto")
    for g in range(n):
        for s in range(a.n_spheres):
            hit = peaks[g, s] > MATCH_THRESHOLD
            ax.text(s, g, f"{peaks[g, s]:.2f}" + (" ✓" if hit else ""), ha="center", va="center", fontsize=7,
                    color="k" if peaks[g, s] > 0.9 else "w")
    ax.set_xticks(range(a.n_spheres))
    ax.set_xticklabels([f"sphere {s + 1}" for s in range(a.n_spheres)], fontsize=8)
    ax.set_yticks(range(n))
    ax.set_yticklabels([f"unit {g + 1}" + ("" if formed[g] else " (not formed)") for g in range(n)], fontsize=7)
    fig.colorbar(im, ax=ax, label="largest ER-M activation")
    ax.set_title(f"Goal matching, {system} rep {a.run.table[i]['rep']} at the end: ✓ = above {MATCH_THRESHOLD:g}",
                 fontsize=9)
    save_figure(fig, fig_dir / "goal_matching.png")


def figure_associations(a: Analysis, fig_dir: Path) -> None:
    """Unit-to-sphere association maps (§5.5): per GRAIL system, each replication's goal units coloured by
    the sphere they are associated with at the end (white: none)."""
    systems = list(a.units)
    fig, axes = plt.subplots(1, len(systems), figsize=(3.4 * len(systems) + 1.2, 3.6), squeeze=False)
    colours = plt.cm.tab10(np.arange(a.n_spheres))
    for ax, s in zip(axes[0], systems):
        u = a.units[s]
        img = np.ones(u.shape + (3,))
        for k in range(a.n_spheres):
            img[u == k] = colours[k, :3]
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(u.shape[1]))
        ax.set_xticklabels(range(1, u.shape[1] + 1), fontsize=7)
        ax.set_yticks(range(u.shape[0]))
        ax.set_yticklabels([a.run.table[i]["rep"] for i in a.idx[s]], fontsize=7)
        ax.set_xlabel("goal unit")
        ax.set_title(s, fontsize=10)
    axes[0][0].set_ylabel("replication")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[k]) for k in range(a.n_spheres)]
    handles.append(plt.Rectangle((0, 0), 1, 1, facecolor="w", edgecolor="k"))
    fig.legend(handles, [*sphere_labels(a.run.cfg), "no sphere"], loc="lower center", ncol=3, fontsize=7,
               frameon=False)
    fig.suptitle("Goal units associated with each sphere at the end", fontsize=10)
    fig.tight_layout(rect=(0, 0.16, 1, 0.94))
    save_figure(fig, fig_dir / "unit_associations.png", tight=False)


REPLICATION_COLUMNS = 5  # panels per row of the per-replication figure


def figure_replications(a: Analysis, fig_dir: Path) -> None:
    """Per-replication cases (§5.5, exp. 3): each replication's test success per sphere, each system's
    replications in rows of REPLICATION_COLUMNS panels (readable on a page)."""
    reps = max(len(v) for v in a.idx.values())
    cols = min(reps, REPLICATION_COLUMNS)
    per_system = -(-reps // cols)
    n_rows = per_system * len(a.systems)
    width = max(2.3 * cols + 0.8, 6.5)
    fig, axes = plt.subplots(n_rows, cols, figsize=(width, 1.9 * n_rows + 0.9), sharex=True, sharey=True,
                             squeeze=False)
    for k, s in enumerate(a.systems):
        for c in range(per_system * cols):
            ax = axes[k * per_system + c // cols, c % cols]
            if c >= len(a.idx[s]):
                ax.axis("off")
                continue
            i = a.idx[s][c]
            for g in range(a.n_spheres):
                ax.plot(a.x_trials, a.run.metrics["test_success"][i, :, g], color=plt.cm.tab10(g), lw=1)
            swapped = a.run.table[i].get("roles") == SWAPPED
            ax.set_title(f"{s} rep {a.run.table[i]['rep']}" + (" (roles swapped)" if swapped else ""), fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_ylim(-0.05, 1.05)
    for row in axes:
        row[0].set_ylabel("test success", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("trials", fontsize=8)
    handles = [plt.Line2D([], [], color=plt.cm.tab10(g)) for g in range(a.n_spheres)]
    ncol = min(a.n_spheres, 4 if width > 9 else 2)
    legend_rows = -(-a.n_spheres // ncol)
    fig.legend(handles, sphere_labels(a.run.cfg), loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, (0.25 + 0.2 * legend_rows) / fig.get_figheight(), 1, 1))
    save_figure(fig, fig_dir / "replications.png", tight=False)


def figure_formed_goals(a: Analysis, fig_dir: Path) -> None:
    """Formed goal units over training (mean over replications), per GRAIL system."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for k, s in enumerate(a.units):  # dashed over solid: systems with the same counts stay visible
        formed = a.run.metrics["goal_formed"][a.idx[s], :, : SYSTEMS[s].goal_units].sum(axis=2)
        ax.plot(a.x_trials, formed.mean(axis=0), label=s, ls=("-", "--", "-.", ":")[k % 4], lw=2.2 - 0.5 * (k % 2))
    ax.axhline(a.n_spheres, color="gray", ls=":", lw=0.8, label=f"{a.n_spheres} spheres")
    mark_schedule(ax, a.run.cfg, a.x_trials[-1])
    ax.set_xlabel("training trials")
    ax.set_ylabel("formed goal units (mean over replications)")
    ax.set_ylim(0, max(SYSTEMS[s].goal_units for s in a.units) + 0.5)
    ax.legend(fontsize=8)
    save_figure(fig, fig_dir / "formed_goals.png")


def figure_goal_selection(a: Analysis, fig_dir: Path) -> None:
    """Which goal level 3 selects in training (§5.2-5.3): per GRAIL system, the mean share of training trials
    per segment whose goal is associated with each sphere (associations at the end), the rest in gray."""
    fig, axes, cols, _ = system_panels(len(a.units), 3.6, 0.7, min_width=7.0)
    labels = [*sphere_labels(a.run.cfg), "other goal units (no sphere) or none formed"]
    for ax, s in zip(axes.flat, a.units):
        shares = a.selection[s].mean(axis=0)
        for k in range(a.n_spheres + 1):
            ax.plot(a.x_trials, shares[:, k], color=plt.cm.tab10(k) if k < a.n_spheres else "gray", lw=1.5,
                    label=labels[k])
        pad = mark_schedule(ax, a.run.cfg, a.x_trials[-1])
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("training trials")
        ax.set_title(f"{s} ({len(a.idx[s])} replications)", fontsize=10, pad=pad)
    legend_rows = close_system_panels(fig, axes, len(a.units), "share of training trials", 4)
    fig.suptitle("Goal selected in training, by the sphere its unit matches" + ("\n" if cols == 1 else " ")
                 + "(mean over replications)", fontsize=11)
    fig.tight_layout(rect=(0, (0.2 + 0.22 * legend_rows) / fig.get_figheight(), 1, 0.95))
    save_figure(fig, fig_dir / "goal_selection.png", tight=False)


def write_numbers(a: Analysis, run_dir: Path) -> None:
    io.write_csv(run_dir / "scores.csv", a.rows)
    io.write_json(run_dir / "stats.json", {
        "criterion": criterion_text(a.run.cfg).replace("≥", ">="), "cap": a.cap,
        "summary": a.summary, "anova_tukey": a.test,
        "unit_associations": {s: u.tolist() for s, u in a.units.items()}})


TUKEY_P_FLOOR = 1e-12  # scipy.stats.studentized_range.sf is 1 - cdf below about this (0 from q ≈ 17, k = 6, df = 54)


def p_text(p: float) -> str:
    """A Tukey HSD p value for the table: 3 significant digits, '< 1e-12' below TUKEY_P_FLOOR."""
    return f"< {TUKEY_P_FLOOR:g}" if p < TUKEY_P_FLOOR else f"{p:.3g}"


def first_goal_lines(a: Analysis) -> list[str]:
    """The per-replication table of first_goals and, per system, the mean final success on each role grouped by
    the role of the first goal formed."""
    rows = first_goals(a)
    if not rows:
        return []
    spheres = range(1, a.n_spheres + 1)
    L = ["## Which goal formed first, per replication (§5.5 exp. 3)", "",
         "The sphere whose goal formed first (the training trial whose event of it first took the winning unit's "
         f"ER-M activation from IR-V to {FORMATION_THRESHOLD:g}, as in the goal-formation figure) and its role in the "
         "replication"
         + (" (the counterbalanced spheres trade roles in the replications marked swapped)"
            if a.run.cfg.world.counterbalance else "") + "; then, per sphere, the trial its goal formed at and its final "
         "test success.", "",
         "| system | rep | roles | first goal: sphere (role) | formed at trial | "
         + " | ".join(f"sphere {k}: formed / success" for k in spheres) + " |", "|---|---|---|---|---|" + "---|" * a.n_spheres]
    for r in rows:
        first = f"{r['first_sphere']} ({r['first_role']})" if r["first_sphere"] else "none formed"
        at = lambda t: f"{t:,}" if t else "-"  # noqa: E731
        L.append(f"| {r['system']} | {r['rep']} | {r['roles']} | {first} | {at(r['first_formed_at'])} | "
                 + " | ".join(f"{at(r[f'formed_sphere{k}'])} / {r[f'success_sphere{k}']:.2f}" for k in spheres) + " |")
    L += ["", "Grouped by the role of the first goal formed: replications, and the mean final success on the sphere of "
          "each role.", "", "| system | first goal's role | n | " + " | ".join(
              f"success, {role}" for role in dict.fromkeys(x for r in rows for x in r["role_success"])) + " |"]
    role_names = list(dict.fromkeys(x for r in rows for x in r["role_success"]))
    L.append("|---|---|---|" + "---|" * len(role_names))
    for s in dict.fromkeys(r["system"] for r in rows):
        for first in dict.fromkeys(r["first_role"] for r in rows if r["system"] == s):
            group = [r for r in rows if r["system"] == s and r["first_role"] == first]
            L.append(f"| {s} | {first} | {len(group)} | " + " | ".join(
                f"{np.mean([r['role_success'][role] for r in group]):.2f}" for role in role_names) + " |")
    return L + [""]


def formed_text(summary: dict) -> str:
    """A system's mean formed goals at the end; '—' for DS and CS (given one goal per sphere)."""
    n = summary.get("formed_goals_at_end")
    return "—" if n is None or not np.isfinite(n) else f"{n:.1f}"


def study_table_lines(a: Analysis) -> list[str]:
    """The study-vs-imjax table (analysis/ch6_study.py): the findings of this run's experiment, measured here and
    on each run report_with.toml sets beside it (``[layouts]``: e.g. the earlier defaults' run); the rows of the
    other experiments are named below it."""
    columns = study_table.by_layout(a, analyse)
    rows = study_table.compare(FINDINGS, columns, kind="")
    measured = [r for r in rows if any(v["verdict"] != study_table.NOT_MEASURED for v in r["ours"].values())]
    others = [r["finding"] for r in rows if r not in measured]
    notes = study_table.run_notes(columns)
    L = ["## Study vs imjax", "",
         "One row per finding of the study's chapter 6 (docs/study_results.md) that this run's experiment can "
         "measure. Scores and tests are the table's below (Tukey HSD at the study's levels); an ordering counts "
         "only in the study's direction and when significant, \"as fast as\" means no significant difference. The "
         "thresholds for the study's words are [D], fixed before the run: `imjax/analysis/ch6_study.py`, "
         "docs/decisions.md (\"Chapter-6 verdict rules\").", ""]
    L += study_table.markdown(measured, notes, kind="") if measured else ["No finding of the study is measurable on "
                                                                           "this run.", ""]
    if others:
        L += [f"Findings of the other experiments ({len(others)}), measured on their runs: " + "; ".join(others) + ".", ""]
    return L


def markdown(a: Analysis, fig_dir: Path, formation_note: str) -> list[str]:
    cfg, manifest, tps = a.run.cfg, a.run.manifest, a.run.cfg.protocol.trials_per_segment
    spheres = range(1, a.n_spheres + 1)
    L = [f"# Chapter 6: goals formed from the eye's events: {' vs '.join(a.systems)}", "",
         f"{len(a.run.table)} replications ({', '.join(f'{s} {len(a.idx[s])}' for s in a.systems)}), {a.cap:,} trials "
         f"each (of {cfg.protocol.trials:,}), a test every {tps} trials ({cfg.protocol.test_trials_per_goal} test trials "
         f"per sphere, learning off). Backend: `{cfg.world.backend}`. Device: {device_text(manifest)}. "
         f"{wall_time_text(manifest)} {git_commit_text(manifest)}", "",
         "Spheres: " + "; ".join(sphere_labels(cfg)) + ".", ""]
    L += study_table_lines(a)
    if a.cap < cfg.protocol.trials:
        L += [f"**Partial run: {a.cap:,} of {cfg.protocol.trials:,} trials.**", ""]
    L += [f"## Scores ({criterion_text(cfg)})", "", censoring_text(a.cap, "the one-way ANOVA and Tukey HSD"), "",
          "| system | n | mean score | median | reached 95% | final success | per sphere | formed goals | steps/trial |",
          "|---|---|---|---|---|---|---|---|---|"]
    for s in a.systems:
        x = a.summary[s]
        L.append(f"| {s} | {x['n']} | {x['mean_score']:,.0f} | {x['median_score']:,.0f} | {x['reached_fraction']:.0%} | "
                 f"{x['mean_final_success']:.2f} | {' / '.join(f'{v:.2f}' for v in x['final_success_per_sphere'])} | "
                 f"{formed_text(x)} | {x['mean_steps_per_trial']:.1f} |")
    an = a.test.get("anova")
    L += ["", "One-way ANOVA over the systems' scores: " + (f"F = {an['F']:.3f} (df {an['df'][0]}, {an['df'][1]}), "
                                                         f"p = {an['p']:.4g}" if an else a.test.get("note", "")), ""]
    if a.test.get("tukey_hsd"):
        names = a.test["groups"]
        L += [f"Tukey HSD, p per pair (below {TUKEY_P_FLOOR:g}: shown as < {TUKEY_P_FLOOR:g}, where scipy's "
              "studentized range loses its precision):", "",
              "| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        L += [f"| {r} | " + " | ".join(p_text(a.test['tukey_hsd'][r][c]) for c in names) + " |" for r in names]
        L.append("")
    L += ["## Arm used for each sphere at the end", "",
          "DS and GRAIL: the arm of the expert that the sphere's goal's selector values most (GRAIL: the goal a test "
          "of the sphere selects; none: no formed goal matches the sphere); CS: the sphere's side.", "",
          "| system | " + " | ".join(f"sphere {g} right / left / none" for g in spheres) + " |",
          "|---|" + "---|" * a.n_spheres]
    for s in a.systems:
        L.append(f"| {s} | " + " | ".join(f"{c['right']} / {c['left']} / {c[NONE]}" for c in a.arm_counts[s]) + " |")
    n_seg = len(a.x_trials)
    head, tail = head_segments(n_seg), tail_segments(n_seg)
    L += ["", "## Expert selection per goal in training", "",
          f"Per goal selected in the first tenth of training (trials 1-{head.stop * tps:,}) and in the last (after "
          f"trial {tail.start * tps:,}): the share of its trials that its most-selected expert took, and the number "
          f"of experts that took at least {EXPERT_FLOOR:.0%} of them (means over goals and replications; CS couples "
          "each goal to one expert); and the training trials' success.", "",
          "| system | top expert's share, first / last tenth | experts used, first / last | training success, "
          "first / last |", "|---|---|---|---|"]
    for s in a.systems:
        f, t = (a.summary[s][f"expert_selection_{p}_tenth"] for p in ("first", "last"))
        L.append(f"| {s} | {f['top_expert_share']:.2f} / {t['top_expert_share']:.2f} | {f['experts_used']:.1f} / "
                 f"{t['experts_used']:.1f} | {f['training_success']:.2f} / {t['training_success']:.2f} |")
    if a.units:
        L += ["", "## Goal units associated with each sphere at the end", "",
              "Replications with a goal unit associated with the sphere (the sphere its formed pattern matches best) / "
              "with a formed unit whose pattern matches the sphere's event at all (ER-M peak > 0.95: one unit may match "
              "two spheres, and a test of a sphere selects among these)"
              + ("; §5.5 exp. 3 expects no unit for a sphere that lights only on its first 10 touches."
                 if len(scored_spheres(cfg)) < a.n_spheres else "."), "",
              "| system | " + " | ".join(f"sphere {g}" for g in spheres) + " |", "|---|" + "---|" * a.n_spheres]
        for s, u in a.units.items():
            matched = a.matching[s].sum(axis=0)
            L.append(f"| {s} | " + " | ".join(f"{int((u == k).any(axis=1).sum())} / {int(matched[k])} of {len(u)}"
                                             for k in range(a.n_spheres)) + " |")
        tail = tail_segments(len(a.x_trials))
        first = int(a.x_trials[tail][0]) - tps
        L += ["", "## Goal selection in training", "",
              f"Share of the training trials after trial {first:,} (the last tenth of {int(a.x_trials[-1]):,}) whose "
              "selected goal unit matches each sphere's event (associations at the end; other: a unit matching none, "
              "or no goal formed).", "",
              "| system | " + " | ".join(f"sphere {g}" for g in spheres) + " | other |",
              "|---|" + "---|" * (a.n_spheres + 1)]
        for s in a.units:
            x = a.summary[s]
            L.append(f"| {s} | " + " | ".join(f"{v:.2f}" for v in x["last_training_goal_shares"]) + " |")
    if any(p < 1 for p in cfg.world.schedule().light_probability):  # a stochastic sphere: exp. 3's cases
        L += [""] + first_goal_lines(a)
    L += ["", "## Figures", ""]
    captions = [("test_success.png", "Test success per sphere (median over replications, interquartile range shaded) and "
                                     "the mean, vs trials, per system."),
                ("score_boxplot.png", "Scores per system (the table above)."),
                ("goal_formation.png", f"Goal formation in a real run: {formation_note}."),
                ("goal_matching.png", "The mismatch example: a goal unit's pattern plus another sphere's event stays "
                                      "under the matching threshold; its own sphere's event exceeds it."),
                ("unit_associations.png", "Unit-to-sphere association maps."),
                ("formed_goals.png", "Formed goal units over training."),
                ("goal_selection.png", "The goal selected in training, by the sphere its unit matches (the table above)."),
                ("replications.png", "Per-replication cases: each replication's test success per sphere.")]
    return L + figure_lines(fig_dir, captions)


def write_report(run: SavedRun) -> str:
    """Every output of a chapter-6 run directory; returns report.md's text."""
    run_dir, fig_dir = output_dirs(run)
    a = analyse(run)
    write_numbers(a, run_dir)
    figure_test_success(a, fig_dir)
    figure_score_boxplot(a, fig_dir)
    formation_note = "no GRAIL system in this run"
    if a.units:
        first = next(iter(a.units))
        formation_note = figure_goal_formation(a, fig_dir, first)
        figure_goal_matching(a, fig_dir, first)
        figure_associations(a, fig_dir)
        figure_formed_goals(a, fig_dir)
        figure_goal_selection(a, fig_dir)
    if len(a.systems) <= 3:
        figure_replications(a, fig_dir)
    return write_markdown(run_dir, markdown(a, fig_dir, formation_note))

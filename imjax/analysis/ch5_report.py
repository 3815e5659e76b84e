"""Chapter-5 outputs (SPEC.md §4.4): scores, Kruskal-Wallis DS vs CS, figures, arm table, report.md."""

from __future__ import annotations

import csv
import io as _io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from imjax.analysis.run_info import device_text, wall_time_text  # noqa: E402
from imjax.analysis.scores import reached_criterion, trials_covered, trials_to_criterion  # noqa: E402
from imjax.analysis.stats import kruskal_dunn  # noqa: E402
from imjax.engine import io  # noqa: E402
from imjax.envs.icub_reach import N_ARM_JOINTS  # noqa: E402

ARM_NAMES = ("right", "left")


def learnt_arms(system: str, expert_q_final: np.ndarray, goal_arms=(0, 0, 1, 1)) -> list[str]:
    """Arm used for each goal at the end: DS the expert its selector values most, CS the fixed map."""
    if system == "CS":
        return [ARM_NAMES[a] for a in goal_arms]
    return [ARM_NAMES[int(np.argmax(row)) // N_ARM_JOINTS] for row in expert_q_final]


def write_report(run_dir: Path, cfg, metrics: dict, table: list[dict], manifest: dict) -> str:
    run_dir = Path(run_dir)
    fig_dir = run_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    tps = cfg.protocol.trials_per_segment
    n_tests = metrics["test_success"].shape[1]
    cap = trials_covered(metrics["test_success"], tps)
    score, final = trials_to_criterion(metrics["test_success"], range(4), tps, cap)
    systems = list(cfg.systems)
    idx = {s: [i for i, r in enumerate(table) if r["system"] == s] for s in systems}
    rows = []
    for i, r in enumerate(table):
        arms = learnt_arms(r["system"], metrics["expert_q"][i, -1])
        rows.append({"system": r["system"], "rep": r["rep"], "score": int(score[i]), "final_success": float(final[i]),
                     **{f"arm_goal{g + 1}": arms[g] for g in range(4)}})
    buf = _io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    io.write_text(run_dir / "scores.csv", buf.getvalue())

    steps = metrics["trial_steps"]
    reached = reached_criterion(score, final, cap)
    summary = {s: {"n": len(idx[s]), "mean_score": float(score[idx[s]].mean()),
                   "median_score": float(np.median(score[idx[s]])), "reached_fraction": float(reached[idx[s]].mean()),
                   "mean_final_success": float(final[idx[s]].mean()),
                   "mean_steps_per_trial": float(steps[idx[s]].mean())} for s in systems}
    test = kruskal_dunn({s: score[idx[s]] for s in systems})
    stats = {"criterion": "first test with mean success over the 4 goals >= 0.95", "cap": cap, "summary": summary,
             "kruskal_wallis": test}
    io.write_json(run_dir / "stats.json", stats)

    x = (np.arange(n_tests) + 1) * tps
    # 1. test success per goal and mean vs trials
    fig, axes = plt.subplots(1, len(systems), figsize=(6 * len(systems), 4.2), sharey=True, squeeze=False)
    for ax, s in zip(axes[0], systems):
        ts = metrics["test_success"][idx[s]]
        for g in range(4):
            ax.plot(x, ts[:, :, g].mean(axis=0), label=f"goal {g + 1}")
        ax.plot(x, ts.mean(axis=(0, 2)), color="k", lw=2, label="mean")
        ax.set_title(f"{s}: test success ({len(idx[s])} replications)")
        ax.set_xlabel("trials")
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("success")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(fig_dir / "test_success.png", dpi=120)
    plt.close(fig)

    # 2. box plots of the score
    fig, ax = plt.subplots(figsize=(5, 4.2))
    ax.boxplot([score[idx[s]] for s in systems], tick_labels=systems, showfliers=False)
    jitter = np.random.default_rng(0)
    for k, s in enumerate(systems):  # every replication's score, jittered sideways
        ax.scatter(k + 1 + jitter.uniform(-0.12, 0.12, len(idx[s])), score[idx[s]], s=10, alpha=0.6, zorder=3)
    if (score >= cap).any():
        ax.axhline(cap, color="gray", ls=":")
    ax.set_ylim(0, None)
    ax.set_ylabel(f"trials to 95% (never: {cap:,})")
    p = test["kruskal"]["p"] if test.get("kruskal") else float("nan")
    ax.set_title(f"score; Kruskal-Wallis p = {p:.3g}")
    fig.tight_layout()
    fig.savefig(fig_dir / "score_boxplot.png", dpi=120)
    plt.close(fig)

    # 3. expert selections for goal 1 in the first DS replication (first 1,000 selections)
    history_note = "no DS replication"
    if "DS" in systems:
        i = idx["DS"][0]
        goals = metrics["trial_goal"][i].reshape(-1)
        experts = metrics["trial_expert"][i].reshape(-1)
        sel = experts[goals == 0][:1000]
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.scatter(np.arange(len(sel)), sel + 1, s=4)
        ax.set_yticks(range(1, 9))
        ax.axhline(4.5, color="gray", ls=":")
        ax.set_xlabel("selection of goal 1")
        ax.set_ylabel("expert (1-4 right, 5-8 left)")
        ax.set_title("DS replication 0: expert selected for goal 1")
        fig.tight_layout()
        fig.savefig(fig_dir / "expert_selection_goal1.png", dpi=120)
        plt.close(fig)
        history_note = f"{len(sel)} selections shown; last 100: expert counts " + str(
            {int(e) + 1: int((sel[-100:] == e).sum()) for e in np.unique(sel[-100:])})

    # 4. steps per trial over training
    fig, ax = plt.subplots(figsize=(6, 4))
    for s in systems:
        ax.plot(x, steps[idx[s]].mean(axis=(0, 2)), label=s)
    ax.set_xlabel("trials")
    ax.set_ylabel("mean steps per training trial")
    ax.legend()
    fig.tight_layout()
    fig.savefig(fig_dir / "steps_per_trial.png", dpi=120)
    plt.close(fig)

    L = ["# Chapter 5: decoupled (DS) vs coupled (CS) goal and expert selection on the iCub", "",
         f"{len(table)} replications, {cap:,} trials each (of {cfg.protocol.trials:,}), test every {tps} trials "
         f"({cfg.protocol.test_trials_per_goal} test trials per goal, learning off). Backend: `{cfg.world.backend}`. "
         f"Device: {device_text(manifest)}. {wall_time_text(manifest)} Git commit {manifest.get('git_commit')}.", ""]
    if cap < cfg.protocol.trials:
        L += [f"**Partial run: {cap:,} of {cfg.protocol.trials:,} trials.**", ""]
    L += ["## Scores (first test with mean success over the 4 goals ≥ 95%)", "",
          "| system | n | mean score | median | reached 95% | final success | steps/trial |", "|---|---|---|---|---|---|---|"]
    for s in systems:
        m = summary[s]
        L.append(f"| {s} | {m['n']} | {m['mean_score']:,.0f} | {m['median_score']:,.0f} | {m['reached_fraction']:.0%} | "
                 f"{m['mean_final_success']:.2f} | {m['mean_steps_per_trial']:.1f} |")
    kw = test.get("kruskal")
    L += ["", "Kruskal-Wallis DS vs CS: " + (f"H = {kw['H']:.3f}, p = {kw['p']:.4g}" if kw else test.get("note", "")), "",
          "## Arm used for each sphere at the end (DS: the expert its selector values most)", "",
          "| system | rep | goal 1 | goal 2 | goal 3 | goal 4 |", "|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['system']} | {r['rep']} | " + " | ".join(r[f"arm_goal{g + 1}"] for g in range(4)) + " |")
    def arm_counts(system):  # "goal 1 16/4, ..." (right/left) over the system's replications
        arms = [[r[f"arm_goal{g + 1}"] for r in rows if r["system"] == system] for g in range(4)]
        return ", ".join(f"goal {g + 1} " + "/".join(str(a.count(name)) for name in ARM_NAMES) for g, a in enumerate(arms))

    L += ["", "Right arm / left arm per goal: " + "; ".join(f"{s} {arm_counts(s)}" for s in systems) + ".", "",
          "## Figures", ""]
    captions = [("test_success.png", "Test success per goal and its mean over the goals vs trials (mean over replications)."),
                ("score_boxplot.png", "Scores per system (the table above)."),
                ("expert_selection_goal1.png", f"Expert selected for goal 1 over training: {history_note}."),
                ("steps_per_trial.png", "Mean steps per training trial (numbers: stats.json)."),
                ("scene_eye.png", "The scene from the right-eye camera (neck at zero, 57° vertical field of view: the two "
                                  "upper spheres are in view, the two lower ones below it)."),
                ("scene_outside.png", "The scene from outside, both arms at mid-range: the four spheres (radius 4 cm).")]
    for name, caption in captions:
        if (fig_dir / name).exists():
            L += [f"![{name}](figures/{name})", "", f"*{caption}* (`figures/{name}`)", ""]
    text = "\n".join(L) + "\n"
    io.write_text(run_dir / "report.md", text)
    return text

"""The study's chapter-5 findings (docs/study_results.md), each measured on a chapter-5 analysis.

A goal's arm is the arm the system uses for it at the end (ch5_report.learnt_arms: DS, the expert its
selector values most; CS, the same-side arm). A goal's score in a replication is the first test at which
that goal's own success is ≥ 95% (trials_to_criterion over the one goal). Thresholds not in the study
are [D] (docs/decisions.md, issue 15).
"""

from __future__ import annotations

import numpy as np

from imjax.analysis.scores import trials_to_criterion
from imjax.analysis.stats import mann_whitney
from imjax.analysis.study_table import Finding, Measured, not_measured, verdict_of
from imjax.envs.icub_reach import ARM_NAMES, same_side_arm

FULL_SUCCESS = 0.99  # [D] mean final success counted as "100%"
SETTLED = 0.8  # [D] share of a goal's last 100 selections on one expert for "settles on it"
STRONG, SIGNIFICANT = 1e-4, 0.05  # the study's p < 0.0001, and the usual 5% level


def _both(a) -> bool:
    return "DS" in a.systems and "CS" in a.systems


def goal_scores(a) -> np.ndarray:
    """[replications, goals] trials to 95% on each goal alone."""
    ts, p = a.run.metrics["test_success"], a.run.cfg.protocol
    return np.stack([trials_to_criterion(ts, [g], p.trials_per_segment, a.cap, p.test_trials_per_goal).score
                     for g in range(a.n_goals)], axis=1)


def arm_choice(a, system: str = "DS") -> list[dict]:
    """Per goal: its side (same-side arm), the system's replications that use the opposite arm at the end,
    and whether most do."""
    out = []
    n = len(a.idx[system])
    for g, (centre, counts) in enumerate(zip(a.run.cfg.world.sphere_centres, a.arm_counts[system])):
        same = ARM_NAMES[same_side_arm(centre)]
        opposite = n - counts[same]
        out.append({"goal": g + 1, "same_side": same, "n": n, "opposite": opposite, "mostly_opposite": opposite > n / 2})
    return out


def _both_reach_full(a) -> Measured:
    if not _both(a):
        return not_measured("DS and CS")
    f = {s: a.summary[s]["mean_final_success"] for s in ("DS", "CS")}
    ours = ", ".join(f"{s} {v:.1%} (n = {a.summary[s]['n']})" for s, v in f.items())
    return Measured(f"mean final success: {ours}",
                    verdict_of([all(v >= FULL_SUCCESS for v in f.values()), all(v >= 0.95 for v in f.values())]))


def _ds_faster(a) -> Measured:
    if not _both(a):
        return not_measured("DS and CS")
    ds, cs = a.summary["DS"], a.summary["CS"]
    k = a.test.get("kruskal")
    p = k["p"] if k else 1.0
    ours = (f"DS {ds['mean_score']:,.0f} vs CS {cs['mean_score']:,.0f} mean trials (n = {ds['n']}, {cs['n']}); "
            + (f"Kruskal-Wallis H = {k['H']:.2f}, p = {p:.2g}" if k else f"no test ({a.test.get('note')})"))
    faster = ds["mean_score"] < cs["mean_score"]
    return Measured(ours, verdict_of([faster and p < STRONG, faster and p < SIGNIFICANT]))


def _opposite_arm(a) -> Measured:
    if "DS" not in a.systems:
        return not_measured("DS")
    choice = arm_choice(a)
    k = sum(c["mostly_opposite"] for c in choice)
    ours = f"{k} of {len(choice)} spheres: " + ", ".join(
        f"goal {c['goal']} ({c['same_side']} side) {c['opposite']}/{c['n']} opposite" for c in choice)
    return Measured(ours, verdict_of([k == 3, 0 < k]))


def _cs_slower_where_opposite(a) -> Measured:
    if not _both(a):
        return not_measured("DS and CS")
    scores, choice = goal_scores(a), arm_choice(a)
    parts, checks = [], []
    for c in choice:
        g = c["goal"] - 1
        ds, cs = scores[a.idx["DS"], g], scores[a.idx["CS"], g]
        p = mann_whitney(ds, cs)["p"]
        cs_slower = cs.mean() > ds.mean() and p < SIGNIFICANT
        parts.append(f"goal {c['goal']} ({'opposite' if c['mostly_opposite'] else 'same side'}): DS {ds.mean():,.0f}, "
                     f"CS {cs.mean():,.0f} (p = {p:.2g})")
        checks.append(cs_slower == c["mostly_opposite"])
    ours = "per-goal mean trials to 95%, Mann-Whitney: " + "; ".join(parts)
    if not any(c["mostly_opposite"] for c in choice):  # nothing to be slower on: the finding does not arise
        return Measured(ours + "; no sphere is reached mostly with the opposite arm", verdict_of([False]))
    return Measured(ours, verdict_of(checks))


def _goal1_history(a) -> Measured:
    if "DS" not in a.systems:
        return not_measured("DS")
    per_arm = a.run.cfg.experts_per_arm
    tried_both, settled, arms = 0, 0, []
    for i in a.idx["DS"]:
        goals = a.run.metrics["trial_goal"][i].reshape(-1)
        experts = a.run.metrics["trial_expert"][i].reshape(-1)[goals == 0]
        first = experts[:1000] // per_arm
        tried_both += int(len(set(first.tolist())) == 2)
        last = experts[-100:]
        top = np.bincount(last).argmax() if last.size else 0
        if last.size and (last == top).mean() >= SETTLED:
            settled += 1
            arms.append(ARM_NAMES[int(top) // per_arm])
    n = len(a.idx["DS"])
    ours = (f"{tried_both} of {n} DS replications try experts of both arms in goal 1's first 1,000 selections; "
            f"{settled} of {n} settle on one expert (≥ {SETTLED:.0%} of the last 100), "
            f"{arms.count('left')} on a left-arm one")
    return Measured(ours, verdict_of([tried_both > n / 2 and settled > n / 2, tried_both > n / 2 or settled > n / 2]))


FINDINGS = [
    Finding("both_full", "both systems reach 100% on the 4 spheres", "100%", _both_reach_full),
    Finding("ds_faster", "the DS reaches 95% faster than the CS", "Kruskal-Wallis p < 0.0001", _ds_faster),
    Finding("opposite_arm", "for 3 of 4 spheres the DS reaches with the opposite arm", "3 of 4", _opposite_arm),
    Finding("cs_slower_opposite", "the CS is slower exactly on the spheres the DS reaches with the opposite arm",
            "slower on those 3, fast on the other", _cs_slower_where_opposite),
    Finding("goal1_history", "goal 1's expert selector tries both arms, then settles on one expert",
            "first 1,000 selections both arms; then one left-arm expert", _goal1_history),
]

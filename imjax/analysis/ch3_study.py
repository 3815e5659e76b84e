"""The study's chapter-3 findings (docs/study_results.md), each measured on one variant of a chapter-3
analysis (analysis/ch3_report.View), per set-up where the study gives them per set-up.

A finding compares conditions at the study's Re = 15 (STUDY_RE) or over the Re sweep, on each
replication's final eaten fraction (the mean of its last tests, ch3_report.FINAL_TESTS), by the median
over a cell's replications; tests are Kruskal-Wallis with Dunn (Bonferroni) post hoc, at the study's
levels. A difference counts only in the study's direction and where significant; "do not differ" and
"not significant" are equivalence rules (no significant Dunn difference at 5%). Words the study gives
no number for are thresholds here [D], fixed in docs/decisions.md ("Chapter-3 verdict rules") before the
runs they judge: "learns to eat", "high", "good" = a median final eaten fraction of at least LEARNS;
"stays low", "does not learn" = under LOW. Set-up 2's ordering is set-up 2's own (the study: extrinsic
≈ sub-tasks there), never set-up 1's.
"""

from __future__ import annotations

import numpy as np

from imjax.analysis.study_table import Finding, Measured, not_measured, verdict_of
from imjax.systems.dopamine import REWARD_EVENTS

STUDY_RE = 15.0  # the study's main comparisons (set-ups 1 and 2)
LEARNS = 0.5  # [D] "learns to eat" / "high" / "good": median final eaten fraction ≥ this
LOW = 0.2  # [D] "stays low" / "does not learn": median final eaten fraction < this
EARLY_TRIALS = 100_000  # [D] "rises fastest": the highest mean eaten over the first 100,000 trials (median curve)
PART = (0.05, 0.95)  # [D] "in part of the steps, neither near 100%": a final share strictly inside this
LOOK_DROP = 0.8  # [D] "looking drops": final look share ≤ this × the peak of its smoothed median curve
FADE_BY = 150_000  # [D] "over the first ~100,000 trials": Rf / Rt halved from their peak by then
LOCKS = 0.5  # [D] "the eye locks on the distractor": on it in ≥ half of the test steps, more than on the food
LATE_SHARE = 0.1  # [D] "late in training": the last 10% of the tests
LATE_RISE = 1.5  # [D] "rises again": late mean ≥ this × the curve's minimum between its first peak and then
P_SIGNIFICANT = 0.05
SMOOTH_BLOCKS = 10  # [D] training blocks (or tests) in the centred running mean of a curve
RISE, FADE = 2.0, 0.5  # [D] "rises then fades": peak ≥ RISE × first value, and last ≤ FADE × peak
CONDITIONS = ("intrinsic", "subtasks", "extrinsic")


def running_mean(y: np.ndarray, n: int = SMOOTH_BLOCKS) -> np.ndarray:
    """The centred mean of n values at each point (the window cut at the ends), along the last axis."""
    y = np.asarray(y, float)
    c = np.concatenate([np.zeros(y.shape[:-1] + (1,)), np.cumsum(y, axis=-1)], axis=-1)
    i = np.arange(y.shape[-1])
    lo, hi = np.maximum(i - (n - 1) // 2, 0), np.minimum(i + n // 2 + 1, y.shape[-1])
    return (c[..., hi] - c[..., lo]) / (hi - lo)


def rise_and_fade(y: np.ndarray, blocks: int = SMOOTH_BLOCKS) -> dict:
    """Of a curve over training blocks (the median over replications, smoothed by a running mean of `blocks`;
    1: block by block): its first value, peak, peak's block, first block after it at half the peak or less
    (None: never) and last value, and whether it rose (peak ≥ RISE × first) and faded (last ≤ FADE × peak)."""
    s = running_mean(y, blocks) if blocks > 1 else np.asarray(y, float)
    first, i, last = float(s[0]), int(np.argmax(s)), float(s[-1])
    peak = float(s[i])
    half = np.nonzero(s[i:] <= peak / 2)[0]
    return {"first": first, "peak": peak, "peak_block": i, "half_block": i + int(half[0]) if half.size else None,
            "last": last, "rose": peak > 0 and peak >= RISE * first, "faded": peak > 0 and last <= FADE * peak}


# -- what the findings read ---------------------------------------------------------------------------

def _key(v, setup: int, re: float = STUDY_RE) -> tuple | None:
    """(setup, Re, variant) of the view's analysis, None when the run lacks a condition there."""
    key = (setup, re, v.variant)
    return key if all(v.a.cell_rows(key, c) for c in CONDITIONS) else None


def _median(v, key, condition, measure="eaten") -> float:
    return float(np.median(v.a.final[(key[0], condition, key[1], key[2])][measure]))


def _dunn(v, key, x, y) -> float:
    """Dunn's Bonferroni-adjusted p of conditions x and y in the key's Kruskal-Wallis (1 when untested)."""
    dunn = v.a.tests[key].get("dunn_bonferroni") or {}
    return float(dunn.get(x, {}).get(y, dunn.get(y, {}).get(x, 1.0)))


def _kruskal(v, key) -> float:
    return float((v.a.tests[key].get("kruskal") or {}).get("p", 1.0))


def _curve(v, key, condition, measure) -> np.ndarray:
    """The smoothed median over the cell's replications of a test measure, test by test."""
    return running_mean(np.median(v.a.measures[measure][v.a.cell_rows(key, condition)], axis=0))


def _res(v, setup: int) -> list[float]:
    return [k[1] for k in v.a.keys(v.variant) if k[0] == setup and _key(v, setup, k[1])]


def _medians_text(v, key) -> str:
    return ", ".join(f"{c} {_median(v, key, c):.2f}" for c in CONDITIONS)


def _faster(v, key, x, y, p: float) -> tuple[bool, str]:
    """x eats more than y (medians) and Dunn p < p."""
    q = _dunn(v, key, x, y)
    return _median(v, key, x) > _median(v, key, y) and q < p, f"{x}-{y} p {q:.2g}"


def _needs(setup: int, re: str = "Re 15") -> Measured:
    return not_measured(f"needs set-up {setup}, {re}, all three conditions")


# -- set-up 1 -----------------------------------------------------------------------------------------

def _s1_both_learn(v) -> Measured:
    key = _key(v, 1)
    if key is None:
        return _needs(1)
    checks = [_median(v, key, c) >= LEARNS for c in ("intrinsic", "subtasks")]
    return Measured(f"medians {_medians_text(v, key)} (n = {len(v.a.cell_rows(key, 'intrinsic'))})", verdict_of(checks))


def _low(setup: int, conditions=("extrinsic",)):
    def measure(v) -> Measured:
        key = _key(v, setup)
        if key is None:
            return _needs(setup)
        return Measured(", ".join(f"{c} median {_median(v, key, c):.3f}" for c in conditions),
                        verdict_of([_median(v, key, c) < LOW for c in conditions]))
    return measure


def _s1_fastest_highest(v) -> Measured:
    key = _key(v, 1)
    if key is None:
        return _needs(1)
    early = v.a.x_trials <= EARLY_TRIALS
    area = {c: float(np.median(v.a.measures["eaten"][v.a.cell_rows(key, c)], axis=0)[early].mean()) for c in CONDITIONS}
    med = {c: _median(v, key, c) for c in CONDITIONS}
    highest = all(med["intrinsic"] > med[c] for c in CONDITIONS[1:])
    fastest = all(area["intrinsic"] > area[c] for c in CONDITIONS[1:])
    return Measured("final medians " + _medians_text(v, key) + f"; mean eaten over the first {EARLY_TRIALS:,} trials "
                    + ", ".join(f"{c} {area[c]:.2f}" for c in CONDITIONS), verdict_of([fastest, highest]))


def _tests(setup: int, kruskal_p: float, greater: tuple, alike: tuple = ()):
    """A set-up's tests at Re 15: Kruskal-Wallis under kruskal_p; each (x, y, p) of `greater` x above y (medians)
    with Dunn p under p; each (x, y) of `alike` with no significant Dunn difference."""
    def measure(v) -> Measured:
        key = _key(v, setup)
        if key is None:
            return _needs(setup)
        kw = _kruskal(v, key)
        checks, texts = [kw < kruskal_p], []
        for x, y, p in greater:
            ok, text = _faster(v, key, x, y, p)
            checks.append(ok)
            texts.append(text)
        for x, y in alike:
            q = _dunn(v, key, x, y)
            checks.append(q >= P_SIGNIFICANT)
            texts.append(f"{x}-{y} p {q:.2g}")
        return Measured(f"Kruskal-Wallis p {kw:.2g}; Dunn " + ", ".join(texts), verdict_of(checks))
    return measure


def _s1_subtasks_behaviour(v) -> Measured:
    key = _key(v, 1)
    if key is None:
        return _needs(1)
    look, touch = _median(v, key, "subtasks", "look_steps"), _median(v, key, "subtasks", "touch_steps")
    curve = _curve(v, key, "subtasks", "look_steps")
    peak = float(curve.max())
    inside = lambda x: PART[0] < x < PART[1]  # noqa: E731
    return Measured(f"final look {look:.2f}, touch {touch:.2f} of test steps; look peak {peak:.2f} at "
                    f"{int(v.a.x_trials[int(curve.argmax())]):,} trials",
                    verdict_of([inside(look), inside(touch), peak > 0 and look <= LOOK_DROP * peak]))


def _rise_fade(event: str):
    def measure(v) -> Measured:
        key = _key(v, 1)
        if key is None:
            return _needs(1)
        y = np.median(v.a.rewards[v.a.cell_rows(key, "intrinsic"), :, REWARD_EVENTS.index(event)], axis=0)
        r = rise_and_fade(y)
        half = None if r["half_block"] is None or r["peak"] <= 0 else int(v.a.x_trials[r["half_block"]])
        return Measured(f"{r['first']:.3g} → peak {r['peak']:.3g} at {int(v.a.x_trials[r['peak_block']]):,} trials → "
                        f"half by {'never' if half is None else format(half, ',')} → {r['last']:.3g}",
                        verdict_of([r["rose"], r["faded"], half is not None and half <= FADE_BY]))
    return measure


def _s1_sweep_extrinsic(v) -> Measured:
    res = _res(v, 1)
    if len(res) < 2:
        return _needs(1, "the Re sweep")
    med = {re: _median(v, (1, re, v.variant), "extrinsic") for re in res}
    return Measured("extrinsic medians " + ", ".join(f"Re {re:g} {m:.2f}" for re, m in med.items()),
                    verdict_of([m < LOW for m in med.values()]))


def _s1_sweep_pair(v) -> Measured:
    res = _res(v, 1)
    if len(res) < 2 or min(res) != 5.0:
        return _needs(1, "the Re sweep from 5")
    checks, parts = [], []
    for re in res:
        key = (1, re, v.variant)
        i, s = _median(v, key, "intrinsic"), _median(v, key, "subtasks")
        if re == 5.0:  # only intrinsic is good
            checks += [i >= LEARNS, s < LEARNS]
        else:  # comparably high
            q = _dunn(v, key, "intrinsic", "subtasks")
            checks += [i >= LEARNS and s >= LEARNS, q >= P_SIGNIFICANT]
            parts.append(f"Re {re:g} {i:.2f}/{s:.2f} (p {q:.2g})")
            continue
        parts.append(f"Re {re:g} {i:.2f}/{s:.2f}")
    return Measured("intrinsic/sub-tasks medians: " + ", ".join(parts), verdict_of(checks))


# -- set-up 2 -----------------------------------------------------------------------------------------

def _s2_intrinsic_most(v) -> Measured:
    key = _key(v, 2)
    if key is None:
        return _needs(2)
    return Measured("medians " + _medians_text(v, key),
                    verdict_of([_median(v, key, "intrinsic") > _median(v, key, c) for c in CONDITIONS[1:]]))


def _s2_low_alike(v) -> Measured:
    key = _key(v, 2)
    if key is None:
        return _needs(2)
    q = _dunn(v, key, "extrinsic", "subtasks")
    low = [_median(v, key, c) < LOW for c in ("extrinsic", "subtasks")]
    return Measured(f"extrinsic {_median(v, key, 'extrinsic'):.3f}, sub-tasks {_median(v, key, 'subtasks'):.3f}; "
                    f"Dunn p {q:.2g}", verdict_of(low + [q >= P_SIGNIFICANT]))


def _s2_subtasks_eye(v) -> Measured:
    key = _key(v, 2)
    if key is None:
        return _needs(2)
    other, food = _median(v, key, "subtasks", "look_distractor_steps"), _median(v, key, "subtasks", "look_steps")
    return Measured(f"sub-tasks eye on the distractor {other:.2f}, on the food {food:.2f} of test steps",
                    verdict_of([other >= LOCKS and other > food]))


def _s2_intrinsic_eye(v) -> Measured:
    key = _key(v, 2)
    if key is None:
        return _needs(2)
    other, food = _curve(v, key, "intrinsic", "look_distractor_steps"), _curve(v, key, "intrinsic", "look_steps")
    n = other.size
    first_half = max(1, n // 2)
    t_other = int(np.argmax(other[:first_half]))
    t_food = int(np.argmax(food))
    late = max(1, int(round(LATE_SHARE * n)))
    between = other[t_other:n - late]
    trough = float(between.min()) if between.size else float(other[t_other])
    late_mean = float(other[n - late:].mean())
    x = v.a.x_trials
    return Measured(f"intrinsic eye: distractor peak {other[t_other]:.2f} at {int(x[t_other]):,} trials, food peak "
                    f"{food[t_food]:.2f} at {int(x[t_food]):,}; distractor trough {trough:.2f}, last "
                    f"{late} tests {late_mean:.2f}",
                    verdict_of([t_other < t_food, late_mean >= LATE_RISE * trough and late_mean > trough]))


def _s2_sweep(v) -> Measured:
    res = _res(v, 2)
    if len(res) < 2:
        return _needs(2, "the Re sweep")
    checks, parts = [], []
    for re in res:
        key = (2, re, v.variant)
        m = {c: _median(v, key, c) for c in CONDITIONS}
        checks += [m["intrinsic"] >= LEARNS, m["subtasks"] < LEARNS and m["extrinsic"] < LEARNS,
                   m["subtasks"] < m["extrinsic"]]
        parts.append(f"Re {re:g} " + "/".join(f"{m[c]:.2f}" for c in CONDITIONS))
    return Measured("intrinsic/sub-tasks/extrinsic medians: " + ", ".join(parts), verdict_of(checks))


FINDINGS = [
    Finding("s1_learn", "set-up 1: intrinsic and sub-tasks both learn to eat",
            f"both learn, Re 15 [D: median final eaten ≥ {LEARNS:g}]", _s1_both_learn),
    Finding("s1_extrinsic", "set-up 1: extrinsic does not learn (stays low)",
            f"stays low [D: median < {LOW:g}]", _low(1)),
    Finding("s1_fastest", "set-up 1: intrinsic rises fastest and ends highest",
            f"fastest [D: highest mean over the first {EARLY_TRIALS:,} trials] and highest final median", _s1_fastest_highest),
    Finding("s1_tests", "set-up 1: the tests", "Kruskal-Wallis p < 0.001; sub-tasks > extrinsic p < 0.001, intrinsic > "
            "extrinsic p < 0.01, sub-tasks vs intrinsic not significant",
            _tests(1, 0.001, (("subtasks", "extrinsic", 0.001), ("intrinsic", "extrinsic", 0.01)),
                   (("subtasks", "intrinsic"),))),
    Finding("s1_subtasks", "set-up 1, sub-tasks: the eye foveates and the arm touches in part of the steps; looking "
            "drops once reaching is learnt",
            f"neither near 100% [D: final share in ({PART[0]:g}, {PART[1]:g})]; [D: final look ≤ {LOOK_DROP:g} × its peak]",
            _s1_subtasks_behaviour),
    Finding("s1_rf", "intrinsic: Rf rises, then fades as its predictor learns",
            f"over the first ~100,000 trials (fig. 3.4) [D: peak ≥ 2 × start, end ≤ 0.5 × peak, half by {FADE_BY:,}]",
            _rise_fade("Rf")),
    Finding("s1_rt", "intrinsic: Rt rises, then fades as its predictor learns", "as Rf (fig. 3.4)", _rise_fade("Rt")),
    Finding("s1_sweep_extrinsic", "set-up 1, Re 5-30: extrinsic never learns",
            f"at any Re [D: median < {LOW:g} at each]", _s1_sweep_extrinsic),
    Finding("s1_sweep_pair", "set-up 1, Re 5-30: intrinsic and sub-tasks comparably high; at Re 5 only intrinsic is good",
            f"[D: both ≥ {LEARNS:g} and no significant Dunn difference at Re ≥ 10; at Re 5 intrinsic ≥ {LEARNS:g}, "
            "sub-tasks not]", _s1_sweep_pair),
    Finding("s2_most", "set-up 2: intrinsic eats most", "highest median, Re 15", _s2_intrinsic_most),
    Finding("s2_low", "set-up 2: extrinsic and sub-tasks both stay low and do not differ",
            f"[D: medians < {LOW:g}]; Dunn not significant", _s2_low_alike),
    Finding("s2_tests", "set-up 2: the tests", "Kruskal-Wallis p < 0.0001; intrinsic > extrinsic p < 0.0001, intrinsic > "
            "sub-tasks p < 0.01",
            _tests(2, 0.0001, (("intrinsic", "extrinsic", 0.0001), ("intrinsic", "subtasks", 0.01)))),
    Finding("s2_subtasks_eye", "set-up 2: the sub-tasks eye locks on the distractor",
            f"[D: on it in ≥ {LOCKS:g} of the final test steps, more than on the food]", _s2_subtasks_eye),
    Finding("s2_intrinsic_eye", "set-up 2: the intrinsic eye looks at the distractor first, then at the food; looking "
            "at the distractor rises again late",
            f"[D: the distractor's peak (first half) before the food's; the last {LATE_SHARE:.0%} of tests ≥ "
            f"{LATE_RISE:g} × the distractor's trough after its peak]", _s2_intrinsic_eye),
    Finding("s2_sweep", "set-up 2, Re 5-30: only intrinsic is high at every Re; sub-tasks below extrinsic",
            f"[D: intrinsic ≥ {LEARNS:g}, the others < {LEARNS:g}, sub-tasks < extrinsic, at each Re]", _s2_sweep),
]

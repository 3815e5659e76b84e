"""The study's chapter-6 findings (docs/study_results.md), each measured on a chapter-6 analysis
(analysis/ch6_report.Analysis) of one experiment's run: a row needs its experiment's systems or schedule and
is "not measured" on the others (exp. 1: DS, GRAIL and CS; exp. 2: a sphere that appears or starts lighting
late; exp. 3: a stochastic sphere, GRAIL and GRAIL_PE).

Scores are trials to 95% mean test success over the scored spheres (ch6_report.scored_spheres), capped, as
the report's table; tests are the report's one-way ANOVA and Tukey HSD, at the study's levels. An ordering
counts only in the study's direction and where significant; "as fast as" / "does not differ" is an
equivalence rule (Tukey p ≥ 0.05). Words the study gives no number for are thresholds here [D], fixed in
docs/decisions.md ("Chapter-6 verdict rules") before the rerun they judge.
"""

from __future__ import annotations

import numpy as np

from imjax.analysis.scores import meets, success_counts
from imjax.analysis.study_table import NOT_MEASURED, Finding, Measured, not_measured, verdict_of
from imjax.core.goal_formation import FORMATION_THRESHOLD
from imjax.systems.grail import SWAPPED

P_SIGNIFICANT = 0.05
REACH_SHARE = 0.5  # [D] a system "reaches 95%": at least half of its replications do (as chapter 4's rule)
FEW_TENS = (10, 100)  # [D] "a few tens of presentations": the median presentations to formation in [10, 100)
LEARNT_WITHIN = 10_000  # [D] "within some thousands of trials of its change": 95% on the sphere within this
ALL_SPHERES = 0.95  # [D] "≈ 100% on all spheres": mean final success ≥ this on each
LEARNS = 0.9  # [D] exp. 3 "learns" a sphere: mean final success on it ≥ this
HALF = (0.25, 0.75)  # [D] "only about half success": a mean final success in this range
NOT_LEARNT = 0.5  # [D] "never learns the normal one": mean final success on it under this
PE_FLOOR = 0.2  # [D] "its PE never falls below ~0.25": the stochastic goal's final selector value ≥ this
NORMAL, STOCHASTIC_PREFIX = "normal", "stochastic"


def _has(a, *systems) -> bool:
    return all(s in a.systems for s in systems)


def _p(p: float) -> str:
    """A p value as text (under 1e-9: '< 1e-9', where the studentized range loses precision)."""
    return f"{p:.2g}" if p >= 1e-9 else "< 1e-9"


def _tukey(a, x, y) -> float:
    return float(a.test["tukey_hsd"][x][y])


def _no_test(a) -> str | None:
    """Where the report ran no Tukey HSD (all scores identical: every replication at the cap), the text that
    stands in place of a p value never computed: the reason and the scores (None: the test ran). An equivalence
    of speeds then has nothing to read ("not measured"); an ordering keeps its verdict from the means."""
    if a.test.get("tukey_hsd"):
        return None
    means = {s: _mean(a, s) for s in a.systems}
    scores = (f"every system's mean score {next(iter(means.values())):,.0f}" if len(set(means.values())) == 1
              else "mean scores " + ", ".join(f"{s} {v:,.0f}" for s, v in means.items()))
    return f"no Tukey test ({a.test.get('note')}): {scores}"


def _mean(a, s) -> float:
    return a.summary[s]["mean_score"]


# -- what the findings read --------------------------------------------------------------------------

def sphere_roles(cfg, row: dict) -> list[str]:
    """Each sphere's role in a replication (§5.5 exp. 3): "normal", "stochastic (p = 0.75)", "first 10 touches",
    or "appears at …" / "lights from …"; a counterbalanced replication (its table's roles) has its pair's swapped."""
    sch = cfg.world.schedule()
    order = list(range(len(cfg.world.sphere_centres)))
    if row.get("roles") == SWAPPED:
        i, j = cfg.world.counterbalance
        order[i], order[j] = order[j], order[i]
    out = []
    for k in order:
        notes = [f"stochastic (p = {sch.light_probability[k]:g})"] if sch.light_probability[k] < 1 else []
        notes += [f"first {sch.light_limit[k]} touches"] if sch.light_limit[k] else []
        notes += [f"appears at {sch.appears_at[k]:,}"] if sch.appears_at[k] else []
        notes += [f"lights from {sch.active_from[k]:,}"] if sch.active_from[k] else []
        out.append(", ".join(notes) or "normal")
    return out


def sphere_events(m: dict, i: int, sphere: int) -> np.ndarray:
    """The training trials (counted from 0) of replication i whose event was `sphere`'s, in order."""
    lit = m["trial_lit"][i].reshape(-1) > 0
    return np.flatnonzero(lit & (m["trial_sphere"][i].reshape(-1) == sphere))


def formation(m: dict, i: int, sphere: int) -> tuple[int, int] | None:
    """(training trial counted from 1, presentations of the event up to it) of the first event of `sphere` that
    took the winner's ER-M activation from IR-V to the formation threshold (as figure_goal_formation marks it);
    None: never."""
    trials = sphere_events(m, i, sphere)
    crossed = np.flatnonzero(m["trial_erm_from_irv"][i].reshape(-1)[trials] >= FORMATION_THRESHOLD)
    return (int(trials[crossed[0]]) + 1, int(crossed[0]) + 1) if crossed.size else None


def formation_trials(m: dict, i: int, n_spheres: int) -> list[int | None]:
    """Per sphere, the training trial (from 1) its goal formed at (formation); None: never."""
    return [None if f is None else f[0] for f in (formation(m, i, k) for k in range(n_spheres))]


def first_goals(a) -> list[dict]:
    """Per GRAIL replication: the sphere (and its role) whose goal formed first (formation_trials), the trial it
    formed at, and each sphere's final test success (§5.5 exp. 3's per-replication cases)."""
    m = a.run.metrics
    out = []
    for s in a.units:
        for i in a.idx[s]:
            roles = sphere_roles(a.run.cfg, a.run.table[i])
            formed = formation_trials(m, i, a.n_spheres)
            row = {"system": s, "rep": a.run.table[i]["rep"], "roles": a.run.table[i].get("roles", "as configured"),
                   **{f"formed_sphere{k + 1}": t for k, t in enumerate(formed)},
                   **{f"success_sphere{k + 1}": float(m["test_success"][i, -1, k]) for k in range(a.n_spheres)}}
            times = [(t, k) for k, t in enumerate(formed) if t is not None]
            if times:
                t, k = min(times)
                row |= {"first_sphere": k + 1, "first_role": roles[k], "first_formed_at": t}
            else:
                row |= {"first_sphere": None, "first_role": "none", "first_formed_at": None}
            row["role_success"] = {roles[k]: row[f"success_sphere{k + 1}"] for k in range(a.n_spheres)}
            out.append(row)
    return out


# -- exp. 1 -------------------------------------------------------------------------------------------

def _exp1_order(a) -> Measured:
    if not _has(a, "DS", "GRAIL", "CS"):
        return not_measured("needs DS, GRAIL and CS (exp. 1)")
    ds, gr, cs = (_mean(a, s) for s in ("DS", "GRAIL", "CS"))
    if why := _no_test(a):  # the order of the means alone: none significant
        return Measured(why, verdict_of([ds < gr, gr < cs, False, False, False]))
    p = {k: _tukey(a, *k) for k in (("DS", "CS"), ("GRAIL", "CS"), ("GRAIL", "DS"))}
    checks = [ds < gr, gr < cs, ds < cs and p[("DS", "CS")] < 0.001, gr < cs and p[("GRAIL", "CS")] < 0.001,
              ds < gr and p[("GRAIL", "DS")] < 0.01]
    return Measured(f"mean scores DS {ds:,.0f}, GRAIL {gr:,.0f}, CS {cs:,.0f}; Tukey p DS-CS {_p(p[('DS', 'CS')])}, "
                    f"GRAIL-CS {_p(p[('GRAIL', 'CS')])}, GRAIL-DS {_p(p[('GRAIL', 'DS')])}", verdict_of(checks))


def _exp1_anova(a) -> Measured:
    if not _has(a, "DS", "GRAIL", "CS"):
        return not_measured("needs DS, GRAIL and CS (exp. 1)")
    an = a.test.get("anova")
    if not an:
        return Measured(f"no ANOVA ({a.test.get('note')})", verdict_of([False]))
    return Measured(f"F = {an['F']:.2f}, p = {_p(an['p'])} over {len(a.systems)} systems", verdict_of([an["p"] < 0.0001]))


def _exp1_reach(a) -> Measured:
    if not _has(a, "DS", "GRAIL", "CS"):
        return not_measured("needs DS, GRAIL and CS (exp. 1)")
    shares = {s: a.summary[s]["reached_fraction"] for s in a.systems}
    return Measured(", ".join(f"{s} {v:.0%}" for s, v in shares.items()) + " of replications reach 95%",
                    verdict_of([v >= REACH_SHARE for v in shares.values()]))


def _like(x, y):
    def measure(a) -> Measured:
        if not _has(a, x, y):
            return not_measured(f"needs {x} and {y} (exp. 1)")
        if why := _no_test(a):
            return Measured(why, NOT_MEASURED)
        p = _tukey(a, x, y)
        return Measured(f"{x} {_mean(a, x):,.0f} vs {y} {_mean(a, y):,.0f}; Tukey p {_p(p)}",
                        verdict_of([p >= P_SIGNIFICANT]))
    return measure


def _exp1_experts(a) -> Measured:
    if not _has(a, "GRAIL", "GRAIL16Ex", "GRAIL32Ex"):
        return not_measured("needs GRAIL, GRAIL16Ex and GRAIL32Ex (exp. 1)")
    if why := _no_test(a):
        return Measured(why, NOT_MEASURED)
    p = {s: _tukey(a, "GRAIL", s) for s in ("GRAIL16Ex", "GRAIL32Ex")}
    return Measured(f"GRAIL {_mean(a, 'GRAIL'):,.0f}, " + ", ".join(f"{s} {_mean(a, s):,.0f} (Tukey p {_p(q)})"
                                                                      for s, q in p.items()),
                    verdict_of([q >= P_SIGNIFICANT for q in p.values()]))


# -- goal formation (any GRAIL run) ---------------------------------------------------------------------

def _presentations_to_formation(a) -> list[int]:
    """Per GRAIL replication and sphere whose goal formed: how many presentations of its event it took (the
    formation trial's included; formation)."""
    found = (formation(a.run.metrics, i, k) for s in a.units for i in a.idx[s] for k in range(a.n_spheres))
    return [f[1] for f in found if f is not None]


def _formation_count(a) -> Measured:
    if not a.units:
        return not_measured("needs a GRAIL system")
    n = _presentations_to_formation(a)
    if not n:
        return Measured("no goal formed", verdict_of([False]))
    med = float(np.median(n))
    return Measured(f"median {med:.0f} presentations (range {min(n)}-{max(n)}, {len(n)} goals formed)",
                    verdict_of([FEW_TENS[0] <= med < FEW_TENS[1]]))


def _limited_sphere(a) -> Measured:
    limits = a.run.cfg.world.schedule().light_limit
    spheres = [k for k, x in enumerate(limits) if x]
    if not a.units or not spheres:
        return not_measured("needs a GRAIL system and a sphere that lights only on its first touches (exp. 3)")
    parts, checks = [], []
    for s, units in a.units.items():
        for k in spheres:
            assoc = int((units == k).any(axis=1).sum())
            formed = sum(formation_trials(a.run.metrics, i, a.n_spheres)[k] is not None for i in a.idx[s])
            checks.append(assoc == 0 and formed == 0)
            parts.append(f"{s}: sphere {k + 1} has a unit in {assoc}, formed in {formed} of {len(units)}")
    return Measured("; ".join(parts), verdict_of(checks))


# -- exp. 2 -------------------------------------------------------------------------------------------

def _changes(a) -> list[tuple[int, int]]:
    """(sphere, trial) of each sphere that appears or starts lighting after trial 0."""
    sch = a.run.cfg.world.schedule()
    return [(k, max(sch.appears_at[k], sch.active_from[k])) for k in range(a.n_spheres)
            if max(sch.appears_at[k], sch.active_from[k]) > 0]


def _exp2_learnt_after_change(a) -> Measured:
    changes = _changes(a)
    if not changes or not a.units:
        return not_measured("needs a GRAIL system and a sphere that appears or starts lighting late (exp. 2)")
    n = a.run.cfg.protocol.test_trials_per_goal
    hit = meets(success_counts(a.run.metrics["test_success"], n), n)  # [rows, tests, spheres]
    parts, checks = [], []
    for s in a.units:
        for k, t0 in changes:
            after = a.x_trials > t0
            delays = []
            for i in a.idx[s]:
                ok = np.flatnonzero(hit[i, :, k] & after)
                delays.append(int(a.x_trials[ok[0]]) - t0 if ok.size else None)
            within = [d is not None and d <= LEARNT_WITHIN for d in delays]
            checks.append(np.mean(within) >= REACH_SHARE)
            done = [d for d in delays if d is not None]
            parts.append(f"{s}, sphere {k + 1} (from {t0:,}): 95% within {LEARNT_WITHIN:,} trials in {sum(within)} of "
                         f"{len(delays)}" + (f", median {np.median(done):,.0f} trials after" if done else ""))
    return Measured("; ".join(parts), verdict_of(checks))


def _exp2_end(a) -> Measured:
    if not _changes(a) or not a.units:
        return not_measured("needs a GRAIL system and a sphere that appears or starts lighting late (exp. 2)")
    parts, checks = [], []
    for s in a.units:
        per = a.summary[s]["final_success_per_sphere"]
        checks += [v >= ALL_SPHERES for v in per]
        parts.append(f"{s}: " + " / ".join(f"{v:.2f}" for v in per))
    return Measured("mean final success per sphere " + "; ".join(parts), verdict_of(checks))


# -- exp. 3 -------------------------------------------------------------------------------------------

def _exp3_rows(a, system: str) -> list[dict] | None:
    """ch6_report.first_goals' rows of `system` where the run has a stochastic sphere (else None)."""
    if system not in a.units or not any(p < 1 for p in a.run.cfg.world.schedule().light_probability):
        return None
    return [r for r in first_goals(a) if r["system"] == system]


def _role_mean(rows, prefix: str) -> float:
    return float(np.mean([v for r in rows for role, v in r["role_success"].items() if role.startswith(prefix)]))


def _exp3_pei(a) -> Measured:
    rows = _exp3_rows(a, "GRAIL")
    if rows is None:
        return not_measured("needs GRAIL and a stochastic sphere (exp. 3)")
    normal, stoch = _role_mean(rows, NORMAL), _role_mean(rows, STOCHASTIC_PREFIX)
    return Measured(f"GRAIL mean final success: normal {normal:.2f}, stochastic {stoch:.2f} (n = {len(rows)})",
                    verdict_of([normal >= LEARNS, stoch >= LEARNS]))


def _exp3_pe_half(a) -> Measured:
    rows = _exp3_rows(a, "GRAIL_PE")
    if rows is None:
        return not_measured("needs GRAIL_PE and a stochastic sphere (exp. 3)")
    normal = _role_mean(rows, NORMAL)
    return Measured(f"GRAIL_PE mean final success on the normal sphere {normal:.2f} (n = {len(rows)})",
                    verdict_of([HALF[0] <= normal <= HALF[1]]))


def _exp3_pe_by_order(a) -> Measured:
    rows = _exp3_rows(a, "GRAIL_PE")
    if rows is None:
        return not_measured("needs GRAIL_PE and a stochastic sphere (exp. 3)")
    stoch_first = [r for r in rows if r["first_role"].startswith(STOCHASTIC_PREFIX)]
    normal_first = [r for r in rows if r["first_role"] == NORMAL]
    checks, parts = [], []
    if stoch_first:
        x = _role_mean(stoch_first, NORMAL)
        checks.append(x < NOT_LEARNT)
        parts.append(f"stochastic first ({len(stoch_first)}): normal {x:.2f}")
    if normal_first:
        x, y = _role_mean(normal_first, NORMAL), _role_mean(normal_first, STOCHASTIC_PREFIX)
        checks.append(x >= LEARNS and y >= LEARNS)
        parts.append(f"normal first ({len(normal_first)}): normal {x:.2f}, stochastic {y:.2f}")
    if len(checks) < 2:  # the study's contrast needs both orders
        parts.append("one order only: the contrast is not measured")
        checks.append(False)
    return Measured("GRAIL_PE mean final success by the first goal formed: " + "; ".join(parts), verdict_of(checks))


def _exp3_pe_floor(a) -> Measured:
    rows = _exp3_rows(a, "GRAIL_PE")
    if rows is None or "goal_q" not in a.run.metrics:
        return not_measured("needs GRAIL_PE, a stochastic sphere and the goal selector's values (exp. 3)")
    values = []
    for n, i in enumerate(a.idx["GRAIL_PE"]):
        k = next(k for k, role in enumerate(_roles(a, i)) if role.startswith(STOCHASTIC_PREFIX))
        units = np.flatnonzero(a.units["GRAIL_PE"][n] == k)
        if units.size:
            values.append(float(a.run.metrics["goal_q"][i, -1, units].max()))
    if not values:
        return Measured("no unit of the stochastic sphere formed", verdict_of([False]))
    return Measured(f"final selector value (TP-PE) of the stochastic sphere's goal: mean {np.mean(values):.2f}, "
                    f"min {min(values):.2f} (n = {len(values)})", verdict_of([float(np.mean(values)) >= PE_FLOOR]))


def _roles(a, i: int) -> list[str]:
    return sphere_roles(a.run.cfg, a.run.table[i])


FINDINGS = [
    Finding("exp1_order", "exp. 1: DS is fastest, then GRAIL, then CS",
            "Tukey: DS vs CS p < 0.001, GRAIL vs CS p < 0.001, GRAIL vs DS p < 0.01", _exp1_order),
    Finding("exp1_anova", "exp. 1: the six systems differ", "one-way ANOVA p < 0.0001", _exp1_anova),
    Finding("exp1_reach", "exp. 1: all reach 95%", f"[D: at least {REACH_SHARE:.0%} of each system's replications]",
            _exp1_reach),
    Finding("exp1_grail4g", "exp. 1: GRAIL4G is as fast as DS (only the extra goal units slow GRAIL)",
            "[D: Tukey p ≥ 0.05]", _like("GRAIL4G", "DS")),
    Finding("exp1_experts", "exp. 1: GRAIL with 16 and with 32 experts does not differ from GRAIL with 8",
            "not significant [D: Tukey p ≥ 0.05]", _exp1_experts),
    Finding("formation", "a goal forms after a few tens of presentations of its event",
            f"the study's example [D: median presentations to formation in [{FEW_TENS[0]}, {FEW_TENS[1]})]",
            _formation_count),
    Finding("limited", "exp. 3: an event seen only 10 times forms no goal unit",
            "none for the sphere lit only on its first 10 touches [D: no unit associated, none formed]", _limited_sphere),
    Finding("exp2_learnt", "exp. 2: each newly lit or appeared sphere is discovered and learnt within some thousands "
            "of trials of its change", f"[D: 95% on it within {LEARNT_WITHIN:,} trials of the change, in at least "
            f"{REACH_SHARE:.0%} of the replications]", _exp2_learnt_after_change),
    Finding("exp2_end", "exp. 2: at the end success is ≈ 100% on all 4 spheres",
            f"[D: mean final success ≥ {ALL_SPHERES:g} on each]", _exp2_end),
    Finding("exp3_pei", "exp. 3: GRAIL with PEI learns both the normal and the stochastic sphere",
            f"[D: mean final success ≥ {LEARNS:g} on each]", _exp3_pei),
    Finding("exp3_pe_half", "exp. 3: GRAIL with PE reaches on average only about half success on the normal sphere",
            f"[D: its mean final success there in [{HALF[0]:g}, {HALF[1]:g}]]", _exp3_pe_half),
    Finding("exp3_pe_order", "exp. 3: PE stays on the stochastic goal where it is found first and never learns the "
            "normal one; found second, both are learnt",
            f"[D: stochastic first: normal < {NOT_LEARNT:g}; normal first: both ≥ {LEARNS:g}; both orders needed]",
            _exp3_pe_by_order),
    Finding("exp3_pe_floor", "exp. 3: PE's signal on the stochastic goal never falls below ~0.25",
            f"[D: the goal's final TP-PE selector value ≥ {PE_FLOOR:g} on average]", _exp3_pe_floor),
]

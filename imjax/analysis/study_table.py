"""The "study vs imjax" table that opens a chapter's report (issue 15).

A chapter lists the study's findings (docs/study_results.md) as ``Finding`` records: what the study
reports, in its words and values, and a function that measures the same thing on one run's analysis and
returns ours, with n and the test, and a verdict. The table has a column pair (ours, verdict) per
layout (the run, and the runs of the same protocol on other layouts that it names in report_with.toml),
and a last column that says on which layouts the finding holds. Only the study's side is written here;
every number of ours comes from the run's data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from imjax.analysis.run_info import short_commits

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED = "reproduced", "partly", "not reproduced", "not measured"


class Measured(NamedTuple):
    ours: str  # our value, with n and the test
    verdict: str  # REPRODUCED | PARTLY | NOT_REPRODUCED | NOT_MEASURED


class Finding(NamedTuple):
    key: str
    finding: str  # what the study found, in a few words
    study: str  # the study's values and tests
    measure: Callable[[Any], Measured]  # analysis -> ours


def verdict_of(checks: list[bool]) -> str:
    """Every check holds: reproduced; some: partly; none: not reproduced (no check: not measured)."""
    if not checks:
        return NOT_MEASURED
    return REPRODUCED if all(checks) else PARTLY if any(checks) else NOT_REPRODUCED


def not_measured(what: str) -> Measured:
    return Measured(f"not in this run ({what})", NOT_MEASURED)


def holds_on(verdicts: dict[str, str], kind: str = "layout") -> str:
    """'every layout', 'A only', 'A, B', 'none' …: the layouts (or other columns, `kind`) on which a finding is
    reproduced (partly reproduced ones are named with 'partly')."""
    measured = {k: v for k, v in verdicts.items() if v != NOT_MEASURED}
    full = [k for k, v in measured.items() if v == REPRODUCED]
    part = [k for k, v in measured.items() if v == PARTLY]
    if not measured:
        return "-"
    if len(full) == len(measured):
        word = kind or "column"
        if len(measured) > 1:
            return f"every {word}"
        return f"{full[0]} only" if len(verdicts) > 1 else f"this {word}"  # the others not measured
    if not full and not part:
        return "none"
    out = ", ".join(full) + (" only" if full and len(measured) > 1 and not part else "")
    if part:
        out += ("; " if full else "") + "partly on " + ", ".join(part)
    return out


def by_layout(analysis, analyse: Callable[[Any], Any]) -> dict[str, Any]:
    """The run's analysis and those of the runs on other layouts that its report_with.toml names
    (``[layouts]``, analysed with `analyse`), by label; the run's own label is ``layout`` there, else "A"
    beside others and "this run" alone."""
    companions = analysis.run.companions
    others = {label: analyse(run) for label, run in companions.get("layouts", {}).items()}
    return {companions.get("layout", "A" if others else "this run"): analysis, **others}


def run_notes(analyses: dict[str, Any]) -> dict[str, str]:
    """Per column, what its run is (markdown's line beside its counts): commit and replications."""
    return {label: f"{short_commits(a.run.manifest)}, {len(a.run.table)} replications:" for label, a in analyses.items()}


def compare(findings: list[Finding], analyses: dict[str, Any], kind: str = "layout") -> list[dict]:
    """Every finding measured on every layout's analysis (or other columns, `kind`): rows for stats.json and the
    markdown."""
    rows = []
    for f in findings:
        per_layout = {label: f.measure(a)._asdict() for label, a in analyses.items()}
        rows.append({"key": f.key, "finding": f.finding, "study": f.study, "ours": per_layout,
                     "holds_on": holds_on({k: v["verdict"] for k, v in per_layout.items()}, kind)})
    return rows


def markdown(rows: list[dict], layout_notes: dict[str, str], kind: str = "layout") -> list[str]:
    """The table, then one line per layout (or other column: `kind` names what the columns are, "" for none)
    saying what it is; one sentence instead where no finding is measured on any layout (a run of other
    conditions, e.g. the PEI-mode sweep)."""
    labels = list(rows[0]["ours"]) if rows else []
    if all(r["ours"][k]["verdict"] == NOT_MEASURED for r in rows for k in labels):
        return [f"None of the study's {len(rows)} findings can be measured on this run: each needs conditions "
                "it does not have (the rows, with what each needs, are in stats.json, `study_vs_imjax`).", ""]
    several = len(labels) > 1
    named = (lambda k: f"{kind} {k}") if kind else str  # noqa: E731
    head = "| # | finding | study | " + (" | ".join(f"imjax, {named(k)} | verdict {k}" for k in labels) if several
                                        else "imjax | verdict")
    head += " | holds on |" if several else " |"
    cols = 3 + 2 * len(labels) + several
    L = [head, "|" + "---|" * cols]
    for i, r in enumerate(rows, 1):
        cells = [str(i), r["finding"], r["study"]]
        for k in labels:
            cells += [r["ours"][k]["ours"], f"**{r['ours'][k]['verdict']}**"]
        if several:
            cells.append(r["holds_on"])
        L.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    counts = {k: {v: sum(r["ours"][k]["verdict"] == v for r in rows) for v in (REPRODUCED, PARTLY, NOT_REPRODUCED)}
              for k in labels}
    L.append("")
    for k in labels:
        c = counts[k]
        name = (named(k)[:1].upper() + named(k)[1:]) if several else "This run"
        L.append(f"- {name}: {layout_notes.get(k, '')} {c[REPRODUCED]} reproduced, {c[PARTLY]} partly, "
                 f"{c[NOT_REPRODUCED]} not reproduced (of {len(rows)}).")
    L.append("")
    return L

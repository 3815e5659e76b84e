"""The front page of a results folder (issue 44): `imjax report --index DIR` writes DIR/README.md, one row per
run directory below DIR (a manifest.json and a report.md; runs under an ``unfinished`` folder left out): its
chapter, what it tests (its report's title), its layout or variant, device and wall time, the study-vs-imjax
verdict counts of its report, and a link to the report. Read from the run directories' small files only.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from imjax.analysis.ch4_scores import is_user_condition, names_pei_mode
from imjax.analysis.run_info import device_text, wall_seconds
from imjax.config import read_toml
from imjax.engine import io

INDEX = "README.md"
# "This run: … 4 reproduced, 7 partly, 4 not reproduced (of 15)." (study_table.markdown); the first is the run's
VERDICTS = re.compile(r"(\d+) reproduced, (\d+) partly, (\d+) not reproduced \(of (\d+)\)")
CHAPTERS = {"ch3": 3, "ch4": 4, "ch4_calibration": 4, "ch5": 5, "ch5_calibration": 5, "ch6": 6}


def run_dirs(root: Path) -> list[Path]:
    """The run directories below root, in path order."""
    return sorted(p.parent for p in Path(root).rglob("manifest.json")
                  if (p.parent / "report.md").exists() and "unfinished" not in p.relative_to(root).parts)


def _title(report: str) -> str:
    first = next((line for line in report.splitlines() if line.startswith("# ")), "# -")
    return first[2:].strip()


def _label(run_dir: Path) -> str:
    """What sets the run apart: its layout (its report_with.toml's own label), the variant folder it is kept in
    (variants/NAME/), what its config sweeps beyond the study's conditions (chapter 3's §2.5 variants, chapter
    4's PEI modes, its user signals); '-' for none."""
    out = []
    with_file = run_dir / "report_with.toml"
    layout = str(read_toml(with_file).get("layout") or "") if with_file.exists() else ""
    if layout:
        out.append(f"layout {layout}" if len(layout) <= 2 else layout)  # "layout A", "new defaults"
    parts = run_dir.parts
    if "variants" in parts[:-1]:
        out.append(parts[parts.index("variants") + 1].replace("_", " "))
    cfg = read_toml(run_dir / "config.toml") if (run_dir / "config.toml").exists() else {}
    if len(cfg.get("variants", [])) > 1:
        out.append(f"{len(cfg['variants'])} §2.5 variants")
    conditions = cfg.get("conditions", [])
    if any(names_pei_mode(c) for c in conditions):
        out.append("PEI modes")
    users = [c for c in conditions if is_user_condition(c)]
    if users:
        out.append("user signal " + ", ".join(c.rpartition(":")[2] for c in users))
    return "; ".join(out) or "-"


def _scale(report: str) -> str:
    """The first sentence of the report's opening paragraph (replications, trials, tests)."""
    lines = [line for line in report.splitlines() if line.strip()]
    text = lines[1] if len(lines) > 1 and not lines[1].startswith(("#", "|", "-")) else ""
    return re.split(r"\.\s+(?=[A-Z])", text, maxsplit=1)[0].strip().rstrip(".")


def _verdicts(report: str) -> str:
    m = VERDICTS.search(report)
    return f"{m[1]} / {m[2]} / {m[3]} of {m[4]}" if m else "-"


def row_of(root: Path, run_dir: Path) -> dict:
    manifest = json.loads((run_dir / "manifest.json").read_text())
    report = (run_dir / "report.md").read_text()
    wall = wall_seconds(manifest)
    experiment = manifest.get("experiment", "?")
    return {"run": run_dir.relative_to(root).as_posix(), "chapter": CHAPTERS.get(experiment, experiment),
            "title": _title(report), "scale": _scale(report), "label": _label(run_dir), "device": device_text(manifest),
            "wall_seconds": wall, "replications": manifest.get("n_replications"), "verdicts": _verdicts(report)}


def markdown(rows: list[dict]) -> list[str]:
    L = ["# Results", "",
         "Every run directory here, one row each: its chapter of the study, what it tests, its layout or variant, "
         "where and how long it ran, and its study-vs-imjax verdicts (reproduced / partly / not reproduced, from "
         "the table its report opens with; - where it has none). Written by `imjax report --index results`; each "
         "report is rebuilt from the run's compact files by `imjax report RUN_DIR`.", "",
         "| chapter | run | what it tests | scale | layout / variant | device | wall time | verdicts |",
         "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        wall = f"{r['wall_seconds']:,.0f} s" if r["wall_seconds"] else "-"
        L.append(f"| {r['chapter']} | [{r['run']}]({r['run']}/report.md) | {r['title']} | {r['scale']} | {r['label']} | "
                 f"{r['device']} | {wall} | {r['verdicts']} |".replace("\n", " "))
    return L + [""]


def write_index(root: Path, dirs: list[Path] | None = None) -> Path:
    """root/README.md over `dirs` (default: run_dirs(root)); returns its path."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(2, "no such results folder", str(root))
    rows = [row_of(root, d) for d in (run_dirs(root) if dirs is None else dirs)]
    path = root / INDEX
    io.write_text(path, "\n".join(markdown(rows)))
    return path

"""How a run ran, in words for its report.md (the device and the wall time from its manifest), and where its outputs go."""

from __future__ import annotations

from pathlib import Path


def device_text(manifest: dict) -> str:
    """'1 × NVIDIA H100 80GB HBM3 (gpu)' from a manifest's device record; for a run whose calls ran on
    different devices, each with the segments it ran: '1 × NVIDIA H200 (gpu) for segments 1-24, 1 × cpu
    (cpu) for segments 25-100'."""
    from imjax.engine.runner import device_words

    if "parts" in manifest:  # a merged run (experiments/runs.merge_runs): each part's, with what it holds
        return "; ".join(f"{device_text(p)}{_holding(p)}" for p in manifest["parts"])
    devices, ends = manifest.get("call_devices") or [], manifest.get("call_segments") or []
    if len(set(devices)) < 2 or len(ends) != len(devices):
        return device_words(manifest.get("device") or {})
    spans, first = [], 1
    for i, (device, end) in enumerate(zip(devices, ends)):
        if i + 1 < len(devices) and devices[i + 1] == device:
            continue  # consecutive calls on one device make one span
        label = device or "an unrecorded device"
        spans.append(f"{label} for segments {first}-{end}" if end is not None else label)
        first = (end or 0) + 1
    return ", ".join(spans)


def _holding(part: dict) -> str:
    """' (GRAIL4G)': what a merged run's part holds (runs.merge_runs' merged_values)."""
    return f" ({', '.join(part['merged_values'])})" if part.get("merged_values") else ""


def git_commit_text(manifest: dict) -> str:
    """'Git commit H.' from a manifest; a merged run's parts' commits, each with what it holds."""
    if "parts" in manifest:
        return "Git commits " + "; ".join(f"{p.get('git_commit')}{_holding(p)}" for p in manifest["parts"]) + "."
    return f"Git commit {manifest.get('git_commit')}."


def short_commits(manifest: dict) -> str:
    """The run's commit as 7 hex digits; a merged run's parts' commits joined by '+'."""
    commits = manifest.get("git_commit") or "?"
    return "+".join(str(c)[:7] for c in (commits if isinstance(commits, list) else [commits]))


def wall_seconds(manifest: dict) -> float:
    """A run's total wall time (s): its calls', or a merged run's parts' together."""
    if "parts" in manifest:
        return sum(_calls_and_total(p)[1] for p in manifest["parts"])
    return _calls_and_total(manifest)[1]


def _calls_and_total(manifest: dict) -> tuple[list[float], float]:
    """(each call's wall seconds, their total) of a run's manifest."""
    calls = [c for c in manifest.get("calls", [manifest.get("wall_seconds_this_call")]) if c is not None]
    return calls, manifest.get("wall_seconds_total", sum(calls))


def wall_time_text(manifest: dict) -> str:
    """'Wall time: T s over N calls (t1 + t2 s); compile C s (last call).' from a manifest; a merged run's
    total and each part's."""
    if "parts" in manifest:
        parts = [(_calls_and_total(p)[1], _holding(p)) for p in manifest["parts"]]
        return (f"Wall time: {sum(t for t, _ in parts):.1f} s in {len(parts)} merged runs ("
                + " + ".join(f"{t:.1f} s{h}" for t, h in parts) + ").")
    calls, total = _calls_and_total(manifest)
    parts = f" over {len(calls)} calls ({' + '.join(f'{c:.1f}' for c in calls)} s)" if len(calls) > 1 else ""
    return f"Wall time: {total:.1f} s{parts}; compile {manifest.get('compile_seconds') or 0:.1f} s (last call)."


def output_dirs(run) -> tuple[Path, Path]:
    """(run directory, its figures/ folder, created) of a SavedRun; temporary files that a killed write
    left there go."""
    from imjax.engine import io

    run_dir = Path(run.run_dir)
    (run_dir / "figures").mkdir(parents=True, exist_ok=True)
    io.remove_temporaries(run_dir)
    return run_dir, run_dir / "figures"


def save_figure(fig, path: Path, dpi: int = 120, tight: bool = True) -> None:
    """A figure as PNG (laid out tight unless the caller laid it out, written atomically), then closed."""
    import matplotlib.pyplot as plt

    from imjax.engine import io

    io.write_figure(path, fig, dpi, tight)
    plt.close(fig)


def write_markdown(run_dir: Path, lines: list[str]) -> str:
    """report.md from its lines; returns its text."""
    from imjax.engine import io

    text = "\n".join(lines) + "\n"
    io.write_text(Path(run_dir) / "report.md", text)
    return text


def figure_lines(fig_dir: Path, captions: list[tuple[str, str]]) -> list[str]:
    """report.md's lines for each (file, caption) whose figure exists: the image, its caption and path."""
    lines = []
    for name, caption in captions:
        if (Path(fig_dir) / name).exists():
            lines += [f"![{name}](figures/{name})", "", f"*{caption}* (`figures/{name}`)", ""]
    return lines

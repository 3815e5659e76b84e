"""Benchmarks (not tests): `imjax bench ch4 | ch5 | scaling`.

Each bench module defines ``add_arguments(parser)`` (its options) and ``main(args)``; the command
line lists the benches of ``BENCHES`` and imports a bench's module only to run it or show its help.
An experiment's bench is declared in its registry record; ``scaling`` (the engine across devices) here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path

from imjax.experiments.registry import EXPERIMENTS

BENCHES = {  # name -> (module, one line for `imjax bench --help`)
    **{e.name: e.bench for e in EXPERIMENTS.values() if e.bench is not None},
    "scaling": ("imjax.bench.scaling", "chapter 4's sweep on one device, then sharded over all local devices"),
}


def add_common(p: argparse.ArgumentParser, batches: str | None, trials: int, trials_help: str) -> None:
    """The options benches share: batch sizes (unless None), trials per measured segment, JSON output."""
    if batches is not None:
        p.add_argument("--batches", default=batches, help="comma-separated batch sizes (default: %(default)s)")
    p.add_argument("--trials", type=int, default=trials, help=trials_help + " (default: %(default)s)")
    p.add_argument("--out", type=Path, default=None,
                   help="also write the measured numbers (not figures: no plot) to this JSON file")


def batch_sizes(text: str) -> list[int]:
    return [int(b) for b in text.split(",")]


def training_text(r: dict, ratios: str = "") -> str:
    """A timed training segment's line after its label: replication-steps/s, the sequential step and its ratio to
    the empty loop (r["sequential_step_vs_empty_loop"]) with any further `ratios`, compile time, steps per trial."""
    return (f"{r['replication_steps_per_second']:>13,.0f} replication-steps/s | sequential step "
            f"{r['sequential_step_seconds'] * 1e6:8.1f} µs ({r['sequential_step_vs_empty_loop']:.1f}× the empty loop"
            f"{', ' + ratios if ratios else ''}) | compile {r['compile_seconds']:.1f} s | "
            f"{r['mean_steps_per_trial']:.0f} steps/trial")


def same_arrays(a: dict, b: dict) -> bool:
    """Whether two runs' metrics (name -> array) are the same arrays, bit for bit."""
    import numpy as np

    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def equal_fraction(a: dict, b: dict) -> float:
    """The fraction of the integer metrics' entries (each trial's goal, expert, success, steps, …) that two runs
    share: 1.0 where the runs are the same trials; below where float rounding tipped a discrete event."""
    import numpy as np

    pairs = [(np.asarray(a[k]), np.asarray(b[k])) for k in a if k in b and np.asarray(a[k]).dtype.kind in "iub"]
    total = sum(x.size for x, _ in pairs)
    return float(sum(np.sum(x == y) for x, y in pairs if x.shape == y.shape) / total) if total else 1.0


@contextlib.contextmanager
def module_flags(*flags):
    """(module, name, value) flags set for the block, then back to what they were: the speed settings a system
    reads when it is built or traced (icub_goal_expert.TRIAL_END_SKIP, grail.QUIET_STEP_SKIP, …)."""
    old = [(module, name, getattr(module, name)) for module, name, _ in flags]
    for module, name, value in flags:
        setattr(module, name, value)
    try:
        yield
    finally:
        for module, name, value in old:
            setattr(module, name, value)


def add_settings_argument(p: argparse.ArgumentParser, settings: tuple) -> None:
    """--settings: which rows of a bench's STEP_SETTINGS (label first) it times; the first row, the earlier XLA
    step every ratio refers to, always."""
    labels = "; ".join(f"{i}: {s[0]}" for i, s in enumerate(settings))
    p.add_argument("--settings", default=",".join(map(str, range(len(settings)))),
                   help=f"comma-separated speed settings to time ({labels}; default: all; 0 is always timed)")


def chosen_settings(text: str, settings: tuple) -> tuple:
    """The rows of `settings` that --settings names, the first row first (the reference)."""
    try:
        picked = sorted({0} | {int(i) for i in text.split(",") if i.strip()})
    except ValueError:
        raise SystemExit(f"--settings: comma-separated indices, got {text!r}") from None
    if picked[-1] >= len(settings):
        raise SystemExit(f"--settings: {picked[-1]} is not a setting (0-{len(settings) - 1})")
    return tuple(settings[i] for i in picked)


def time_settings(name: str, batch: int, settings: tuple, run, floor: float) -> tuple[list[dict], dict]:
    """run(setting) -> (figures, metrics by row) for each speed setting, its sequential step's ratios to the empty
    loop (floor, seconds) and to the first setting's step (the earlier XLA step, timed in the same call), and
    whether its arrays are the first's; one line printed each. Returns (the figures, the first's metrics)."""
    out, first_rows = [], None
    for setting in settings:
        r, rows = run(setting)
        if first_rows is None:
            first, first_rows = r, rows
        r["sequential_step_vs_empty_loop"] = r["sequential_step_seconds"] / floor
        r["ratio_step_vs_earlier_xla_step"] = r["sequential_step_seconds"] / first["sequential_step_seconds"]
        r["same_arrays_as_earlier_xla_step"] = same_arrays(rows, first_rows)
        r["integer_entries_equal_fraction"] = equal_fraction(rows, first_rows)
        out.append(r)
        print(f"{name:5s} {setting[0]:38s} batch {batch:5d}: " + training_text(
            r, f"{r['ratio_step_vs_earlier_xla_step']:.2f}× the earlier XLA step, same arrays: "
               f"{r['same_arrays_as_earlier_xla_step']} (integer entries equal: "
               f"{100 * r['integer_entries_equal_fraction']:.1f}%)"), flush=True)
    return out, first_rows


def write_json(out: Path | None, figures: dict) -> None:
    """The figures, with the XLA_FLAGS they were measured under (compiler options change the timings)."""
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({**figures, "xla_flags": os.environ.get("XLA_FLAGS", "")}, indent=2))

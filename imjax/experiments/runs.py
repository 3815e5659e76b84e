"""What `imjax run`, `imjax sweep` and `imjax report` do for each experiment."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from imjax import config as cfgmod
from imjax.config import ConfigError
from imjax.core import user_signals
from imjax.engine import distributed, lock, run, store
from imjax.engine.store import SavedRun
from imjax.experiments import registry
from imjax.experiments.registry import config_from_dict, load_config

REPO_RESULTS = Path("results")


def config_text(cfg) -> str:
    """The text of a config that its runs' checkpoints are fingerprinted with (engine/runner.config_fingerprint)."""
    return cfgmod.dumps_toml(cfgmod.to_dict(cfg))


def _default_out(cfg, name: str) -> Path:
    return REPO_RESULTS / cfg.experiment / name


def run_config(path: Path, args, cfg=None, name: str | None = None, command: str = "run") -> Path:
    """`imjax run` / `imjax sweep`: the experiment's plan through the engine, then its compact metrics and
    its report (unless --no-report), or the command that continues a run stopped early. In one of several
    processes (`imjax run --distributed`, engine/distributed.py) process 0 alone writes the outputs."""
    cfg = cfg if cfg is not None else load_config(path)
    experiment = registry.get(cfg.experiment)
    out = args.out or _default_out(cfg, name or Path(path).stem)
    plan = experiment.resolve("plan")(cfg)
    print(experiment.resolve("describe")(cfg, plan), flush=True)
    policy = experiment.resolve("policy")(cfg)
    with lock.hold(out) if distributed.is_main() else contextlib.nullcontext():  # run, compact and report: one writer
        res = run(plan, out, resume=args.resume, overwrite=args.overwrite, config_text=config_text(cfg),
                  progress=not args.no_progress, max_segments=args.max_segments, max_seconds=args.max_seconds,
                  seed=cfg.seed, checkpoint_every=policy.checkpoint_every, should_stop=policy.should_stop,
                  call_start=getattr(args, "call_start", None))
        if not distributed.is_main():
            return out
        if res.finished:
            store.write_compact(out, experiment.resolve("compact")(cfg, res.metrics, plan.table))
            if not args.no_report:
                print(report(out))
                print(f"[{cfg.experiment}] report: {(Path(out) / 'report.md').resolve()}; figures: "
                      f"{(Path(out) / 'figures').resolve()}")
        else:
            print(f"[{cfg.experiment}] stopped after {res.segments_done}/{plan.n_segments} segments; "
                  f"continue with: imjax {command} {path} --out {out} --resume")
    return out


def load_sweep(path: Path):
    """A sweep file: ``base`` (a config path, relative to the sweep file) and ``[axes]`` overrides."""
    data = cfgmod.read_toml(path)
    unknown = sorted(set(data) - {"base", "axes", "description"})
    if unknown:
        raise ConfigError(f"{path}: unknown key {unknown[0]}; a sweep has base, axes, description")
    if "base" not in data:
        raise ConfigError(f"{path}: missing key 'base' (the config file the sweep starts from)")
    if not isinstance(data["base"], str):
        raise ConfigError(f"{path}: base must be a config file's path (a string), got {data['base']!r}")
    axes = data.get("axes", {})
    if not isinstance(axes, dict):
        raise ConfigError(f"{path}: axes must be a table of dotted overrides ([axes] or axes = {{...}}), got {axes!r}")
    base = (Path(path).parent / data["base"]).resolve()
    return config_from_dict(cfgmod.read_toml(base), cfgmod.flatten(axes), source=str(path))


def run_sweep(path: Path, args) -> Path:
    cfg = load_sweep(path)
    return run_config(path, args, cfg=cfg, name=Path(path).stem, command="sweep")


REPORT_WITH = "report_with.toml"


def load_companions(run_dir: Path) -> dict:
    """report_with.toml of a run directory, if any: the other runs its report sets beside its own, as
    tables of label = run directory (relative to this one), each read as a SavedRun; other values as
    written (e.g. ``layout = "A"``, this run's label)."""
    path = Path(run_dir) / REPORT_WITH
    if not path.exists():
        return {}
    out = {}
    for key, value in cfgmod.read_toml(path).items():
        if not isinstance(value, dict):
            out[key] = value
            continue
        out[key] = {}
        for label, rel in value.items():
            if not isinstance(rel, str):
                raise ConfigError(f"{path}: {key}.{label} must be a run directory (a string), got {rel!r}")
            other = (Path(run_dir) / rel).resolve()
            if not other.is_dir():
                raise ConfigError(f"{path}: {key}.{label} = {rel!r}: no run directory at {other}")
            out[key][label] = load_run(other, companions=False)
    return out


def load_run(run_dir: Path, compact: bool = True, companions: bool = True) -> SavedRun:
    """Read a run directory (any experiment). compact: its metrics as its report reads them, the compact
    arrays (metrics_compact.npz, or metrics.npz packed where there is none, e.g. a merged run), so that a
    report written at the end of a run and one rebuilt from a fresh clone are the same bytes; else
    every metric of metrics.npz. companions: also the runs its report_with.toml names (load_companions)."""
    try:
        metrics, source, table, manifest = store.read_run(run_dir, full=not compact)
    except store.RunFileError as e:
        raise ConfigError(str(e)) from None
    cfg = load_config(Path(run_dir) / "config.toml")
    _check_metrics(Path(run_dir) / source, metrics, table, manifest)
    bad = sorted(k for k, a in metrics.items() if a.dtype.kind == "f" and not np.isfinite(a).all())
    if bad:
        raise ConfigError(f"{Path(run_dir) / source}: non-finite values (NaN or ±inf) in {', '.join(bad)}: a diverged "
                          "run has no report")
    try:  # the experiment's compact form reads every metric its report needs: a missing one is named here
        packed = registry.get(cfg.experiment).resolve("compact")(cfg, metrics, table)
    except KeyError as e:
        raise ConfigError(f"{Path(run_dir) / source}: no metric {e} (a {cfg.experiment} report needs it)") from None
    except ValueError as e:  # e.g. test success that is no count of successes (analysis/scores.success_counts)
        raise ConfigError(f"{Path(run_dir) / source}: {e}") from None
    if compact and source == store.METRICS:
        metrics = store.unpack(packed)
    return SavedRun(Path(run_dir), cfg, metrics, table, manifest, load_companions(run_dir) if companions else {})


def _check_metrics(path: Path, metrics: dict, table: list, manifest: dict) -> None:
    """The manifest and the table are what imjax writes, and every metric array is [replications, segments
    done, ...], as they say."""
    run_dir = Path(path).parent
    if not isinstance(manifest, dict) or not isinstance(manifest.get("segments_done"), int):
        raise ConfigError(f"{run_dir / 'manifest.json'}: not a manifest written by imjax (a JSON object with "
                          f"segments_done), got {type(manifest).__name__}")
    if not isinstance(table, list) or not all(isinstance(r, dict) for r in table):
        raise ConfigError(f"{run_dir / 'replications.json'}: not a replication table (a list of objects)")
    want = (len(table), manifest.get("segments_done"))
    for name, a in metrics.items():
        if a.shape[:2] != want:
            raise ConfigError(f"{path}: metric {name} has shape {a.shape}, expected ({want[0]} replications, "
                              f"{want[1]} segments, ...) from replications.json and manifest.json")


def report(run_dir: Path) -> str:
    """`imjax report`: the experiment's report writer over the run directory, holding its lock."""
    with lock.hold(run_dir, create=False):
        saved = load_run(run_dir)
        return registry.get(saved.cfg.experiment).resolve("report")(saved)


def merge_runs(run_dirs: list[Path], out: Path, overwrite: bool = False, replace: bool = False) -> Path:
    """One run directory from runs of the same config that differ only in the field their experiment's
    registry record names in ``parts_by`` (chapter 4: ``conditions``, chapter 6: ``systems``), e.g. a sweep
    run in parts, one device call each: tables and metrics side by side, the parts' manifests kept. A
    replication's numbers depend on its own row (seed, condition or system, replication, ...) only, so the
    merge equals the run of all of them at once (tested). replace: a later part's values replace the same
    values' rows of the earlier parts, in their place (a system rerun after a fix; the manifest names them).
    The metrics are every part's metrics.npz where all have one, else their compact metrics.
    """
    from imjax.engine.runner import prepare_run_dir

    if len(run_dirs) < 2:
        raise ConfigError("merge: give at least two run directories")
    out = Path(out)
    if out.resolve() in [Path(d).resolve() for d in run_dirs]:
        raise ConfigError(f"merge: --out {out} is one of the runs to merge; give merge's --out a new directory "
                          "(--overwrite replaces only an earlier merge's output, never an input)")
    full = all((Path(d) / store.METRICS).exists() for d in run_dirs)
    parts = [load_run(d, compact=not full, companions=False) for d in run_dirs]
    first = parts[0]
    experiment = first.cfg.experiment
    parts_by = registry.get(experiment).parts_by
    if parts_by is None:
        raise ConfigError(f"{first.run_dir}: {experiment} runs are not merged (no parts_by in its registry record)")
    field, row_key, may_differ = parts_by
    for p in parts:
        if p.cfg.experiment != experiment:
            raise ConfigError(f"{p.run_dir}: a {p.cfg.experiment!r} run, {first.run_dir} is {experiment!r}")

    def rest_of(cfg) -> dict:
        """The config without what parts may differ in: the parts_by fields, and the engine settings
        (grouping, checkpoints), which do not change the numbers (tested)."""
        return {k: v for k, v in cfgmod.to_dict(cfg).items() if k not in (field, *may_differ, "engine")}

    owner: dict[str, int] = {}  # value -> the part whose rows the merge takes, in the merged order
    replaced: dict[str, str] = {}
    for i, p in enumerate(parts):
        if rest_of(p.cfg) != rest_of(first.cfg):
            raise ConfigError(f"{p.run_dir}: its config differs from {first.run_dir}'s in more than "
                              + ", ".join(repr(f) for f in (field, *may_differ)) + " (and 'engine')")
        for k, a in p.metrics.items():
            if k in first.metrics and a.shape[2:] != first.metrics[k].shape[2:]:
                raise ConfigError(f"{p.run_dir}: metric {k} has per-segment shape {a.shape[2:]}, {first.run_dir}: "
                                  f"{first.metrics[k].shape[2:]} (chapter 6: run a part in the whole run's shapes, "
                                  "shapes_of)")
        if p.manifest["segments_done"] != first.manifest["segments_done"]:
            raise ConfigError(f"{p.run_dir}: {p.manifest['segments_done']} segments done, {first.run_dir}: "
                              f"{first.manifest['segments_done']}; merge runs that stopped at the same segment")
        for value in getattr(p.cfg, field):
            if value in owner and not replace:
                raise ConfigError(f"{p.run_dir}: {row_key} {value} is already in another run (--replace: take "
                                  "the later run's)")
            if value in owner:
                replaced[value] = str(parts[owner[value]].run_dir)
            owner[value] = i
    rows = [(i, r) for value, i in owner.items() for r, row in enumerate(parts[i].table)
            if user_signals.is_point_of(row[row_key], value)]  # the value's rows: itself, or its parameter points
    tables = {f: [cfgmod.to_dict(t) for v, i in owner.items() for t in getattr(parts[i].cfg, f) if t.name == v]
              for f in may_differ if any(hasattr(t, "name") for p in parts for t in getattr(p.cfg, f))}
    merged = cfgmod.override_many(first.cfg, {field: list(owner), **tables})  # each value's tables (ch4's signals)
    prepare_run_dir(out, resume=False, overwrite=overwrite, check_only=True)  # every refusal before any write
    with lock.hold(out):
        prepare_run_dir(out, resume=False, overwrite=overwrite)
        _write_merge(out, parts, owner, replaced, rows, merged, experiment)
    return out


def _write_merge(out: Path, parts: list, owner: dict, replaced: dict, rows: list, merged, experiment: str) -> None:
    """The merged run directory's files (merge_runs, under the directory's lock)."""
    from imjax.engine import io

    first = parts[0]
    manifests = [p.manifest for p in parts]
    keep = ("experiment", "seed", "versions", "segments_done", "n_segments", "trials_per_segment")
    manifest = {**{k: first.manifest.get(k) for k in keep}, "merged_from": [str(p.run_dir) for p in parts],
                "n_replications": len(rows), "complete": all(m["complete"] for m in manifests),
                "wall_seconds_total": float(sum(m.get("wall_seconds_total", 0.0) for m in manifests)),
                "compile_seconds": float(sum(m.get("compile_seconds") or 0.0 for m in manifests)),
                "device": [m.get("device") for m in manifests], "git_commit": [m.get("git_commit") for m in manifests],
                "parts": [{**m, "merged_values": [v for v, i in owner.items() if i == k]} for k, m in enumerate(manifests)],
                **({"replaced": replaced} if replaced else {})}
    names = set.intersection(*(set(p.metrics) for p in parts))
    io.write_text(out / "config.toml", config_text(merged))
    metrics = {k: np.stack([parts[i].metrics[k][r] for i, r in rows]) for k in sorted(names)}
    table = [parts[i].table[r] for i, r in rows]
    io.write_npz(out / store.METRICS, metrics)
    if all(p.manifest["complete"] for p in parts):  # as a finished run has: what `imjax report` reads, to commit
        store.write_compact(out, registry.get(experiment).resolve("compact")(merged, metrics, table))
    io.write_json(out / "replications.json", table)
    io.write_json(out / "manifest.json", manifest)

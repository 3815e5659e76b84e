"""What `imjax run`, `imjax sweep` and `imjax report` do for each experiment."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from imjax import config as cfgmod
from imjax.config import ConfigError
from imjax.engine import run
from imjax.experiments.registry import config_from_dict, load_config

REPO_RESULTS = Path("results")


def _default_out(cfg, name: str) -> Path:
    return REPO_RESULTS / cfg.experiment / name


def _run(plan, out, args, cfg, text: str, **options):
    """engine.run with the command line's options (resume, overwrite, stops, progress) and the config's seed."""
    return run(plan, out, resume=args.resume, overwrite=args.overwrite, config_text=text,
               progress=not args.no_progress, max_segments=args.max_segments, max_seconds=args.max_seconds,
               seed=cfg.seed, **options)


def run_config(path: Path, args, cfg=None, name: str | None = None, command: str = "run") -> Path:
    cfg = cfg if cfg is not None else load_config(path)
    out = args.out or _default_out(cfg, name or Path(path).stem)
    text = cfgmod.dumps_toml(cfgmod.to_dict(cfg))
    if cfg.experiment == "ch4_calibration":
        from imjax.analysis.calibration import write_outputs
        from imjax.experiments import ch4_calibration as cal

        plan, cands = cal.build_plan(cfg)
        print(f"[calibration] {len(cands)} candidates × {cfg.replications} replications", flush=True)
        res = _run(plan, out, args, cfg, text, should_stop=cal.stop_when_all_reached(cfg), checkpoint_every=50)
        print(write_outputs(out, cfg, cands, res.metrics["train_successes"][..., 0]))
        return out
    if cfg.experiment == "ch5":
        from imjax.experiments import ch5

        plan = ch5.build_plan(cfg)
        print(f"[ch5] {plan.n_rows} replications ({', '.join(cfg.systems)}), {cfg.protocol.trials:,} trials each, "
              f"backend {cfg.world.backend}", flush=True)
        _run(plan, out, args, cfg, text, checkpoint_every=cfg.engine.checkpoint_every)
        if not args.no_report:
            print(report(out))
        return out
    from imjax.experiments import ch4

    plan = ch4.build_plan(cfg)
    print(f"[ch4] {plan.n_rows} replications ({', '.join(f'{g}: {len(i)}' for g, i in plan.groups.items())}), "
          f"{cfg.protocol.trials:,} trials each", flush=True)
    res = _run(plan, out, args, cfg, text, checkpoint_every=cfg.engine.checkpoint_every)
    if res.manifest["complete"] and not args.no_report:
        print(report(out))
    elif not res.manifest["complete"]:
        print(f"[ch4] stopped after {res.segments_done}/{plan.n_segments} segments; "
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
    base = (Path(path).parent / data["base"]).resolve()
    axes = data.get("axes", {})
    flat = {}

    def walk(prefix, d):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(prefix + k + ".", v)
            else:
                flat[prefix + k] = v
    walk("", axes)
    return config_from_dict(cfgmod.read_toml(base), flat, source=str(path))


def run_sweep(path: Path, args) -> Path:
    cfg = load_sweep(path)
    return run_config(path, args, cfg=cfg, name=Path(path).stem, command="sweep")


class SavedRun(NamedTuple):
    """What a run directory holds: its config, metrics by name, replication table and manifest."""

    run_dir: Path
    cfg: object
    metrics: dict
    table: list
    manifest: dict


def load_run(run_dir: Path) -> SavedRun:
    """Read a run directory (any experiment); every missing file is named."""
    run_dir = Path(run_dir)
    missing = [n for n in ("metrics.npz", "config.toml", "replications.json", "manifest.json") if not (run_dir / n).exists()]
    if missing:
        raise FileNotFoundError(f"{run_dir}: {'; '.join(f'no {n}' for n in missing)} (is this a run directory?)")
    with np.load(run_dir / "metrics.npz") as z:
        metrics = {k: z[k] for k in z.files}
    return SavedRun(run_dir, load_config(run_dir / "config.toml"), metrics,
                    json.loads((run_dir / "replications.json").read_text()),
                    json.loads((run_dir / "manifest.json").read_text()))


def report(run_dir: Path) -> str:
    run_dir, cfg, metrics, table, manifest = load_run(run_dir)
    if cfg.experiment == "ch4_calibration":
        from imjax.analysis.calibration import write_outputs
        from imjax.experiments import ch4_calibration as cal

        return write_outputs(run_dir, cfg, cal.candidates(cfg), metrics["train_successes"][..., 0])
    if cfg.experiment == "ch5":
        from imjax.analysis.ch5_report import write_report as write_ch5

        return write_ch5(run_dir, cfg, metrics, table, manifest)
    from imjax.analysis.ch4_report import write_report

    return write_report(run_dir, cfg, metrics, table, manifest)


def merge_runs(run_dirs: list[Path], out: Path, overwrite: bool = False) -> Path:
    """One chapter-4 run directory from runs of the same config that differ only in ``conditions``
    (e.g. a sweep run in parts, one device call each): tables and metrics side by side, the parts'
    manifests kept. A replication's numbers depend on (seed, condition, learning-rate index,
    replication) only, so the merge equals the run of all conditions at once (tested).
    """
    from imjax.engine import io
    from imjax.engine.runner import prepare_run_dir

    if len(run_dirs) < 2:
        raise ConfigError("merge: give at least two run directories")
    parts = [load_run(d) for d in run_dirs]
    for p in parts:
        if p.cfg.experiment != "ch4":
            raise ConfigError(f"{p.run_dir}: merge takes chapter-4 runs, this one is {p.cfg.experiment!r}")
    first = parts[0]

    def rest_of(cfg) -> dict:
        """The config without what parts may differ in: conditions, and the engine settings (grouping,
        checkpoints), which do not change the numbers (tested)."""
        return {k: v for k, v in cfgmod.to_dict(cfg).items() if k not in ("conditions", "engine")}

    conditions: list[str] = []
    for p in parts:
        if rest_of(p.cfg) != rest_of(first.cfg):
            raise ConfigError(f"{p.run_dir}: its config differs from {first.run_dir}'s in more than 'conditions' "
                              "(and 'engine')")
        if p.manifest["segments_done"] != first.manifest["segments_done"]:
            raise ConfigError(f"{p.run_dir}: {p.manifest['segments_done']} segments done, {first.run_dir}: "
                              f"{first.manifest['segments_done']}; merge runs that stopped at the same segment")
        twice = sorted(set(p.cfg.conditions) & set(conditions))
        if twice:
            raise ConfigError(f"{p.run_dir}: condition {twice[0]} is already in another run")
        conditions += list(p.cfg.conditions)
    merged = cfgmod.override(first.cfg, "conditions", conditions)
    out = Path(out)
    prepare_run_dir(out, resume=False, overwrite=overwrite)
    manifests = [p.manifest for p in parts]
    keep = ("experiment", "seed", "versions", "segments_done", "n_segments", "trials_per_segment")
    manifest = {**{k: first.manifest.get(k) for k in keep}, "merged_from": [str(p.run_dir) for p in parts],
                "n_replications": sum(len(p.table) for p in parts),
                "complete": all(m["complete"] for m in manifests),
                "wall_seconds_total": float(sum(m.get("wall_seconds_total", 0.0) for m in manifests)),
                "compile_seconds": float(sum(m.get("compile_seconds") or 0.0 for m in manifests)),
                "device": [m.get("device") for m in manifests], "git_commit": [m.get("git_commit") for m in manifests],
                "parts": manifests}
    io.write_text(out / "config.toml", cfgmod.dumps_toml(cfgmod.to_dict(merged)))
    io.write_npz(out / "metrics.npz", {k: np.concatenate([p.metrics[k] for p in parts], axis=0) for k in first.metrics})
    io.write_json(out / "replications.json", [row for p in parts for row in p.table])
    io.write_json(out / "manifest.json", manifest)
    return out

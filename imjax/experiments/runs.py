"""What `imjax run`, `imjax sweep` and `imjax report` do for each experiment."""

from __future__ import annotations

import json
from pathlib import Path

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


def run_config(path: Path, args, cfg=None, name: str | None = None) -> Path:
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
              f"continue with: imjax run {path} --out {out} --resume")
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
    return run_config(path, args, cfg=cfg, name=Path(path).stem)


def report(run_dir: Path) -> str:
    run_dir = Path(run_dir)
    if not (run_dir / "metrics.npz").exists():
        raise FileNotFoundError(f"{run_dir}: no metrics.npz (is this a run directory?)")
    cfg = load_config(run_dir / "config.toml")
    with np.load(run_dir / "metrics.npz") as z:
        metrics = {k: z[k] for k in z.files}
    table = json.loads((run_dir / "replications.json").read_text())
    manifest = json.loads((run_dir / "manifest.json").read_text())
    if cfg.experiment == "ch4_calibration":
        from imjax.analysis.calibration import write_outputs
        from imjax.experiments import ch4_calibration as cal

        return write_outputs(run_dir, cfg, cal.candidates(cfg), metrics["train_successes"][..., 0])
    if cfg.experiment == "ch5":
        from imjax.analysis.ch5_report import write_report as write_ch5

        return write_ch5(run_dir, cfg, metrics, table, manifest)
    from imjax.analysis.ch4_report import write_report

    return write_report(run_dir, cfg, metrics, table, manifest)

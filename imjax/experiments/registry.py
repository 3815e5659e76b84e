"""The registry: the one place an experiment is declared.

A record names, as ``"module:attribute"`` strings resolved on first use (so that listing the
experiments or running chapter 4 imports neither MuJoCo nor the other chapters):

- ``config``: the frozen config dataclass (``experiment = "<name>"`` in a TOML file picks it);
- ``plan``: ``build_plan(cfg) -> engine.Plan``;
- ``describe``: ``describe(cfg, plan) -> str``, the line ``imjax run`` prints before the run;
- ``report``: ``write_report(run: engine.store.SavedRun) -> str``, the run directory's outputs;
- ``policy``: ``policy(cfg) -> RunPolicy``, when to checkpoint and whether to stop early (default: every
  ``cfg.engine.checkpoint_every`` segments, no early stop);
- ``compact``: ``compact(cfg, metrics, table) -> dict``, the metrics its report needs, packed without
  loss (engine/store.py) into the ``metrics_compact.npz`` committed beside a full run;
- ``bench``: (module, one-line help) of ``imjax bench <name>``, or None: the module defines
  ``add_arguments(parser)`` and ``main(args)``;
- ``parts_by``: (config field, replication-table key, other config fields the parts may differ in) that
  one run's parts may split, for ``imjax merge`` (its replications depend on their own row only), or None.

A new experiment is a module (its config, plan, describe, policy) plus one record here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imjax import config as cfgmod
from imjax.config import ConfigError


@dataclass(frozen=True)
class Experiment:
    """One experiment: its name, a one-line summary, and where its parts live ("module:attribute")."""

    name: str
    summary: str  # one line for `imjax list`
    config: str  # the config dataclass
    plan: str  # build_plan(cfg) -> Plan
    describe: str  # describe(cfg, plan) -> str
    policy: str  # policy(cfg) -> RunPolicy
    compact: str  # compact(cfg, metrics, table) -> parts of engine.store.pack
    report: str  # write_report(run: SavedRun) -> str
    bench: tuple[str, str] | None = None  # (bench module, one line for `imjax bench --help`): imjax/bench
    configs: tuple[str, ...] = ()  # its files under configs/, smallest first
    parts_by: tuple[str, str, tuple[str, ...]] | None = None  # (config field, table key, …): `imjax merge`

    def resolve(self, what: str) -> Any:
        """The object a field names ("module:attribute"), imported on first use."""
        module, attribute = getattr(self, what).split(":")
        return getattr(importlib.import_module(module), attribute)


def checkpoint_every_engine_setting(cfg):
    """The default policy (an engine.plan.RunPolicy): a checkpoint every cfg.engine.checkpoint_every
    segments, no early stop. (Imported here, not at the top: listing the experiments imports no JAX.)"""
    from imjax.engine.plan import RunPolicy

    return RunPolicy(cfg.engine.checkpoint_every)


def _record(name: str, summary: str, module: str, config_class: str, report: str, bench: tuple[str, str] | None = None,
            configs: tuple[str, ...] = (), policy: str | None = None,
            parts_by: tuple[str, str, tuple[str, ...]] | None = None) -> Experiment:
    """A record whose module defines build_plan, describe and compact (the experiment contract), and policy
    where it is not the default (checkpoint_every_engine_setting)."""
    m = f"imjax.experiments.{module}"
    return Experiment(name, summary, config=f"{m}:{config_class}", plan=f"{m}:build_plan", describe=f"{m}:describe",
                      policy=policy or f"{__name__}:checkpoint_every_engine_setting", compact=f"{m}:compact",
                      report=report, bench=bench, configs=configs, parts_by=parts_by)


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    _record("ch3", "chapter 3 (models.md §2): the dopamine model, an eye and an arm learn to eat from intrinsic "
            "reinforcements", "ch3", "Ch3Config", "imjax.analysis.ch3_report:write_report",
            bench=("imjax.bench.ch3", "chapter 3: replication-steps/s of the training loop against a plain NumPy loop"),
            configs=("configs/ch3_smoke.toml", "configs/ch3_full.toml")),
    _record("ch4", "chapter 4 (models.md §3): 14 IM signals select among 8 actor-critic experts on a 2-D arm", "ch4",
            "Ch4Config", "imjax.analysis.ch4_report:write_report",
            bench=("imjax.bench.ch4", "chapter 4: replication-steps/s of the training loop against a plain NumPy loop"),
            configs=("configs/ch4_smoke.toml", "configs/ch4_full.toml"), parts_by=("conditions", "condition", ("signals",))),
    _record("ch4_calibration", "chapter 4's object layout (models.md §3.1): trials to 95% of one expert per candidate",
            "ch4_calibration", "CalibrationConfig", "imjax.analysis.calibration:write_report",
            configs=("configs/ch4_calibration_smoke.toml", "configs/ch4_calibration.toml", "configs/ch4_calibration_b.toml"),
            policy="imjax.experiments.ch4_calibration:policy"),
    _record("ch5", "chapter 5 (models.md §4): decoupled (DS) vs coupled (CS) goal and expert selection on the iCub",
            "ch5", "Ch5Config", "imjax.analysis.ch5_report:write_report",
            bench=("imjax.bench.ch5", "chapter 5: the MJX iCub world and the DS training loop against MuJoCo's C library"),
            configs=("configs/ch5_smoke.toml", "configs/ch5_full.toml")),
    _record("ch5_calibration", "chapter 5's sphere layout (issue 16): trials to 95% of one arm's expert per candidate",
            "ch5_calibration", "Ch5CalibrationConfig", "imjax.analysis.ch5_calibration:write_report",
            configs=("configs/ch5_calibration_smoke.toml", "configs/ch5_calibration.toml"),
            policy="imjax.experiments.ch5_calibration:policy"),
    _record("ch6", "chapter 6 (models.md §5): GRAIL forms its own goals from what the eye sees, against DS and CS",
            "ch6", "Ch6Config", "imjax.analysis.ch6_report:write_report",
            bench=("imjax.bench.ch6", "chapter 6: GRAIL's level 1 and training loop against chapter 5's DS, in one call"),
            configs=("configs/ch6_exp1_smoke.toml", "configs/ch6_exp2_smoke.toml", "configs/ch6_exp3_smoke.toml",
                     "configs/ch6_goal_formation.toml", "configs/ch6_exp1.toml", "configs/ch6_exp2.toml",
                     "configs/ch6_exp3.toml"), parts_by=("systems", "system", ("shapes_of",))),
)}


def get(name: str) -> Experiment:
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def listing() -> str:
    """One line per experiment: name, summary, configs (for `imjax list` and `imjax run --help`)."""
    width = max(map(len, EXPERIMENTS))
    return "\n".join(f"{e.name:<{width}}  {e.summary}" + (f"\n{'':<{width}}  configs: {', '.join(e.configs)}"
                                                          if e.configs else "") for e in EXPERIMENTS.values())


def load_config(path: str | Path, overrides: dict | None = None):
    """Read a config file (its ``experiment`` key picks the dataclass), apply dotted overrides."""
    data = cfgmod.read_toml(path)
    return config_from_dict(data, overrides, source=str(path))


def config_from_dict(data: dict, overrides: dict | None = None, source: str = "config"):
    name = data.get("experiment")
    if name not in EXPERIMENTS:
        raise ConfigError(f"{source}: key 'experiment' must be one of {sorted(EXPERIMENTS)}, got {name!r}")
    cfg = cfgmod.from_dict(get(name).resolve("config"), data)
    return cfgmod.override_many(cfg, overrides) if overrides else cfg

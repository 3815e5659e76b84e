"""One registry: experiment name -> config class, plan builder and output writer."""

from __future__ import annotations

from pathlib import Path

from imjax import config as cfgmod
from imjax.config import ConfigError

_CONFIG_CLASSES = {"ch4": ("ch4", "Ch4Config"), "ch4_calibration": ("ch4_calibration", "CalibrationConfig"),
                   "ch5": ("ch5", "Ch5Config")}


def _config_class(name: str):
    """The config dataclass of an experiment, importing only that experiment (ch4 needs no MuJoCo)."""
    import importlib

    module, cls = _CONFIG_CLASSES[name]
    return getattr(importlib.import_module(f"imjax.experiments.{module}"), cls)


def load_config(path: str | Path, overrides: dict | None = None):
    """Read a config file (its ``experiment`` key picks the dataclass), apply dotted overrides."""
    data = cfgmod.read_toml(path)
    return config_from_dict(data, overrides, source=str(path))


def config_from_dict(data: dict, overrides: dict | None = None, source: str = "config"):
    name = data.get("experiment")
    if name not in _CONFIG_CLASSES:
        raise ConfigError(f"{source}: key 'experiment' must be one of {sorted(_CONFIG_CLASSES)}, got {name!r}")
    cfg = cfgmod.from_dict(_config_class(name), data)
    for key, value in (overrides or {}).items():
        cfg = cfgmod.override(cfg, key, value)
    return cfg

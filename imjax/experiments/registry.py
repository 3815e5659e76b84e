"""One registry: experiment name -> config class, plan builder and output writer."""

from __future__ import annotations

from pathlib import Path

from imjax import config as cfgmod
from imjax.config import ConfigError


def _experiments():
    from imjax.experiments import ch4, ch4_calibration, ch5

    return {"ch4": ch4.Ch4Config, "ch4_calibration": ch4_calibration.CalibrationConfig, "ch5": ch5.Ch5Config}


def load_config(path: str | Path, overrides: dict | None = None):
    """Read a config file (its ``experiment`` key picks the dataclass), apply dotted overrides."""
    data = cfgmod.read_toml(path)
    return config_from_dict(data, overrides, source=str(path))


def config_from_dict(data: dict, overrides: dict | None = None, source: str = "config"):
    exps = _experiments()
    name = data.get("experiment")
    if name not in exps:
        raise ConfigError(f"{source}: key 'experiment' must be one of {sorted(exps)}, got {name!r}")
    cfg = cfgmod.from_dict(exps[name], data)
    for key, value in (overrides or {}).items():
        cfg = cfgmod.override(cfg, key, value)
    return cfg

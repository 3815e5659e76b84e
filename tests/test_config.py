import subprocess
import sys

import pytest

from imjax.config import ConfigError, override
from imjax.experiments import ch4
from imjax.experiments.registry import config_from_dict, load_config
from imjax.experiments.runs import load_sweep


def test_committed_configs_and_sweep_load():
    full = load_config("configs/ch4_full.toml")
    assert full.protocol.trials == 400_000 and len(full.conditions) == 14
    assert len(ch4.replication_table(full)) == 2520
    sweep = load_sweep("sweeps/ch4_signals.toml")
    assert len(ch4.replication_table(sweep)) == 2520
    smoke = load_config("configs/ch4_smoke.toml")
    # CI-sized: under 0.03% of the full run's replication-trials (12 × 20,000 against 2,520 × 400,000)
    assert len(ch4.replication_table(smoke)) * smoke.protocol.trials <= 0.0003 * 2520 * 400_000
    load_config("configs/ch4_calibration.toml")
    ch5_full = load_config("configs/ch5_full.toml")
    assert ch5_full.replications == 20 and ch5_full.protocol.trials == 20_000 and ch5_full.protocol.max_steps == 800
    assert load_config("configs/ch5_smoke.toml").protocol.trials < 1_000


@pytest.mark.parametrize("data, message", [
    ({"experiment": "ch4", "sed": 1}, "unknown key sed"),
    ({"experiment": "ch4", "protocol": {"trails": 5}}, "unknown key protocol.trails"),
    ({"experiment": "ch4", "seed": "zero"}, "seed: expected an integer"),
    ({"experiment": "ch4", "protocol": {"trials": 1.5}}, "protocol.trials: expected an integer"),
    ({"experiment": "ch4", "expert": {"gamma": 1.5}}, r"expert.gamma: 1.5 is out of range"),
    ({"experiment": "ch4", "conditions": ["PE-XX"]}, "conditions: 'PE-XX' is not allowed"),
    ({"experiment": "ch4", "predictor": {"pei_mode": "abs2"}}, "predictor.pei_mode"),
    ({"experiment": "ch4", "protocol": {"trials": 1000, "trials_per_segment": 300}}, "multiple of"),
    ({"experiment": "ch9"}, "key 'experiment' must be one of"),
    ({"experiment": "ch4", "world": {"object_centres": [[0, 1]]}}, "need 8 objects"),
    ({"experiment": "ch5", "world": {"backend": "magic"}}, "world.backend"),
    ({"experiment": "ch5", "systems": ["DS", "XS"]}, "systems"),
    ({"experiment": "ch5", "learning": {"alpha_goal": 2.0}}, "learning.alpha_goal: 2.0 is out of range"),
    ({"experiment": "ch4", "expert": {"lr_critic": 1e6}}, r"expert.lr_critic: 1000000.0 is out of range \[0.0, 1.0\]"),
    ({"experiment": "ch5", "learning": {"lr_actor": 5.0}}, "learning.lr_actor: 5.0 is out of range"),
    ({"experiment": "ch5", "world": {"sphere_centres": []}}, "need at least one sphere"),
])
def test_bad_config_names_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_missing_file_and_override():
    with pytest.raises(ConfigError, match="config file not found"):
        load_config("configs/nope.toml")
    cfg = override(ch4.Ch4Config(), "predictor.lrs", [0.1])
    assert cfg.predictor.lrs == (0.1,)
    with pytest.raises(ConfigError, match="unknown key predictor.lr"):
        override(cfg, "predictor.lr", 0.1)


def test_cli_rejects_bad_config_before_compute(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "ch4"\n[expert]\nlr_actor = -1.0\n')
    out = subprocess.run([sys.executable, "-m", "imjax", "run", str(bad), "--out", str(tmp_path / "r")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "expert.lr_actor: -1.0 is out of range" in out.stderr
    assert not (tmp_path / "r").exists()
    help_out = subprocess.run([sys.executable, "-m", "imjax", "--help"], capture_output=True, text=True, timeout=60)
    assert help_out.returncode == 0 and "sweep" in help_out.stdout


def test_the_sweep_parts_cover_the_sweep_once():
    from imjax.config import to_dict

    whole = load_sweep("sweeps/ch4_signals.toml")
    parts = [load_sweep(f"sweeps/ch4_signals_{p}.toml") for p in ("tp", "sp", "sap_pe", "sap_pei", "kb")]
    ids = lambda cfg: [(r.condition, r.lr_index, r.rep) for r in ch4.replication_table(cfg)]  # noqa: E731 (lr: nan)
    rows = [row for p in parts for row in ids(p)]
    assert sorted(rows) == sorted(ids(whole)) and len(set(rows)) == len(rows) == 2520
    strip = lambda c: {k: v for k, v in to_dict(c).items() if k != "conditions"}  # noqa: E731
    assert all(strip(p) == strip(whole) for p in parts)


def test_every_registry_record_resolves_and_its_configs_load():
    """Each experiment's record names importable parts, and its committed configs pick that experiment."""
    import importlib

    from imjax.bench import BENCHES
    from imjax.experiments.registry import EXPERIMENTS, load_config

    for name, record in EXPERIMENTS.items():
        for part in ("config", "plan", "describe", "policy", "compact", "report"):
            assert callable(record.resolve(part)), (name, part)
        for path in record.configs:
            assert load_config(path).experiment == name, path
    for module, _ in BENCHES.values():
        bench = importlib.import_module(module)
        assert callable(bench.add_arguments) and callable(bench.main), module

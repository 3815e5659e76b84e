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
    # values that pass a range check and mean nothing (NaN passes every comparison)
    ({"experiment": "ch4", "world": {"object_radius": float("nan")}}, "world.object_radius: expected a finite number"),
    ({"experiment": "ch4", "selector": {"tau_pe": float("inf")}}, "selector.tau_pe: expected a finite number"),
    ({"experiment": "ch5", "learning": {"gamma": float("nan")}}, "learning.gamma: expected a finite number"),
    ({"experiment": "ch4", "protocol": {"test_trials_per_task": 0}}, r"test_trials_per_task: 0 is out of range \[1"),
    ({"experiment": "ch5", "protocol": {"test_trials_per_goal": 0}}, r"test_trials_per_goal: 0 is out of range \[1"),
    ({"experiment": "ch4", "world": {"learnable_tasks": []}}, "world.learnable_tasks: name at least one task"),
    ({"experiment": "ch4", "world": {"learnable_tasks": [0, 0, 1]}}, "world.learnable_tasks: each task may appear once"),
    ({"experiment": "ch4", "world": {"learnable_tasks": [0, 4]}}, "task 4's object at .* is out of the arm's reach"),
    ({"experiment": "ch4", "conditions": []}, "conditions: name at least one condition"),
    ({"experiment": "ch5", "systems": []}, "systems: name at least one system"),
    ({"experiment": "ch6", "systems": []}, "systems: name at least one system"),
    ({"experiment": "ch6", "world": {"counterbalance": [0, 7]}}, r"world.counterbalance: two different sphere indices"),
    ({"experiment": "ch5", "world": {"sphere_centres": [[-0.27, 0.05, 0.3], [5, 5, 5]]}},
     r"sphere 2 at \(5.0, 5.0, 5.0\) m is out of reach of both arms"),
    ({"experiment": "ch6", "world": {"sphere_centres": [[5, 5, 5]]}}, "sphere 1 .* is out of reach of both arms"),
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


def test_a_reachable_object_and_sphere_pass_and_the_reach_bound_holds_for_the_model():
    """The reach checks' bounds: every committed layout passes them (test_committed_configs_and_sweep_load);
    the ch4 grid's gap is under the radius for a disc touching the reachable set and over it beyond;
    no random configuration's fingertip gets farther from its shoulder than icub_reach.reach_bounds."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from imjax.envs import arm2d, icub_reach

    assert arm2d.reach_gap(np.array([[8.5, 0.0], [8.0, 0.0], [5.0, -5.0], [0.0, -0.5]])).round(2).tolist()[:2] == [0.45, -0.05]
    assert arm2d.reach_gap(np.array([[5.0, -5.0]]))[0] > 2  # below the shoulder's right: no hand position near
    world = icub_reach.ICubReach()
    q = jax.random.uniform(jax.random.key(0), (4000, 8), minval=world.lo, maxval=world.hi)
    tips = np.asarray(jax.jit(jax.vmap(world.fingertips))(q))
    for arm, (anchor, reach) in enumerate(icub_reach.reach_bounds()):
        far = np.linalg.norm(tips[:, arm] - np.asarray(anchor), axis=1).max()
        assert reach - 0.05 < far <= reach, (arm, far, reach)
    assert icub_reach.out_of_reach(icub_reach.SPHERE_CENTRES, icub_reach.SPHERE_RADIUS) == []
    assert jnp.isfinite(tips).all()


def test_config_and_sweep_files_that_are_no_config_get_one_line_errors(tmp_path):
    from imjax.experiments.runs import load_sweep

    binary = tmp_path / "latin1.toml"
    binary.write_bytes('experiment = "ch4"\n# caf\xe9\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="not a text file in UTF-8"):
        load_config(binary)
    (tmp_path / "base.toml").write_text('experiment = "ch4"\n')
    for text, message in (("base = 5", "base must be a config file's path"),
                          ('base = "base.toml"\naxes = 5', "axes must be a table of dotted overrides")):
        sweep = tmp_path / "sweep.toml"
        sweep.write_text(text + "\n")
        with pytest.raises(ConfigError, match=message):
            load_sweep(sweep)


def test_the_earlier_defaults_are_config_variants_and_pei_mode_reaches_chapters_5_and_6():
    """Issue 42: every chapter's actor biases are fixed by default (eq. 3.8) with "learned" a config value;
    chapter 3's predictors have no bias (eq. 3.12) and its fovea is a point; chapters 5-6 take pei_mode."""
    from imjax.core import signals
    from imjax.experiments import ch3, ch5, ch6

    for data, get in (({"experiment": "ch4"}, lambda c: ch4.system_params(c, ch4.replication_table(c)[0]).expert),
                      ({"experiment": "ch5"}, lambda c: ch5.params_of(c).expert),
                      ({"experiment": "ch6"}, lambda c: ch6.params_of(c, "GRAIL").expert),
                      ({"experiment": "ch3"}, lambda c: ch3.params_of(c, "intrinsic", 15.0).expert)):
        assert not bool(get(config_from_dict(data)).learn_bias), data
    assert bool(ch4.system_params(config_from_dict({"experiment": "ch4", "expert": {"actor_bias": "learned"}}),
                                  ch4.replication_table(ch4.Ch4Config())[0]).expert.learn_bias)
    cfg = config_from_dict({"experiment": "ch3", "variants": ["default", "actor_bias=learned+predictor_bias=learned"]})
    default, earlier = (ch3.params_of(cfg, "intrinsic", 15.0, v) for v in cfg.variants)
    assert not bool(default.codings.predictor_bias) and float(default.geometry.fovea_radius) == 0.0
    assert bool(earlier.codings.predictor_bias) and bool(earlier.expert.learn_bias)
    with pytest.raises(ConfigError, match="actor_bias"):
        config_from_dict({"experiment": "ch3", "variants": ["actor_bias=free"]})
    assert ch5.params_of(config_from_dict({"experiment": "ch5"})).pei_mode == signals.PEI_MODES.index("abs")
    positive = config_from_dict({"experiment": "ch6", "learning": {"pei_mode": "positive"}})
    assert ch6.params_of(positive, "GRAIL").pei_mode == signals.PEI_MODES.index("positive")
    with pytest.raises(ConfigError, match="learning.pei_mode"):
        config_from_dict({"experiment": "ch5", "learning": {"pei_mode": "absolute"}})

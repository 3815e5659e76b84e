"""Chapter 3's §2.5 variants (experiments/ch3.py): parsed with clear errors, and traced, so that a variant
row of a mixed batch equals a run whose config makes the same choices directly."""

import jax
import numpy as np
import pytest

from imjax.config import ConfigError
from imjax.experiments import ch3

EVERY_CHOICE = ("hand_radius=0.25+fovea_radius=0.25+mouth=-4:-3:-2.3:-1.7+carry=snap+grasp_error=noise"
                "+off_retina=clip+touch_flag=rbf")


def test_variants_parse_and_bad_ones_are_named():
    assert ch3.parse_variant("default") == {}
    assert ch3.parse_variant("hand_radius=0+carry=snap") == {"hand_radius": 0.0, "carry": "snap"}
    assert ch3.parse_variant("mouth=-4:-3:-2.3:-1.7")["mouth"] == (-4.0, -3.0, -2.3, -1.7)
    for bad, words in (("hand_radius=2", "outside"), ("radius=1", "name=value"), ("carry=glue", "one of"),
                       ("fovea_radius=big", "not a number"), ("mouth=0:-1:0:1", "x0 < x1"),
                       ("carry=snap+carry=rigid", "twice")):
        with pytest.raises(ConfigError, match=words):
            ch3.parse_variant(bad)
    with pytest.raises(ConfigError, match="each value may appear once"):
        ch3.Ch3Config(variants=("default", "default")).validate()


def _segment(cfg: ch3.Ch3Config):
    plan = ch3.build_plan(cfg)
    states = jax.jit(plan.init_fn)(*plan.init_args)
    states, metrics = jax.jit(plan.segment_fn)(states, plan.inputs, 0)
    return plan, states, metrics


def test_a_traced_variant_equals_the_config_that_makes_its_choices():
    """One program holds the default and a variant changing every §2.5 choice; the variant's row equals the
    single row of a config whose fields make those choices (same key: the variant is not in it)."""
    protocol = ch3.Ch3Protocol(trials=4, trials_per_segment=4, test_trials=2, max_steps=40)
    base = dict(setups=(1,), conditions=("intrinsic",), replications=1, protocol=protocol)
    mixed = ch3.Ch3Config(variants=("default", EVERY_CHOICE), **base)
    direct = ch3.Ch3Config(world=ch3.Ch3World(hand_radius=0.25, fovea_radius=0.25, mouth=(-4.0, -3.0, -2.3, -1.7),
                                              carry="snap", off_retina="clip"),
                           learning=ch3.Ch3Learning(grasp_error="noise", touch_flag="rbf"), **base)
    plan, states, metrics = _segment(mixed)
    assert [r["variant"] for r in plan.table] == ["default", EVERY_CHOICE]
    _, one_states, one_metrics = _segment(direct)
    g = "setup1-intrinsic"
    for a, b in zip(jax.tree.leaves((states[g], metrics[g])), jax.tree.leaves((one_states[g], one_metrics[g]))):
        np.testing.assert_array_equal(np.asarray(a)[1], np.asarray(b)[0])
    # the variant changed the run: the same key, other arm weights
    assert not np.array_equal(np.asarray(states[g].arm.actor_w[0]), np.asarray(states[g].arm.actor_w[1]))

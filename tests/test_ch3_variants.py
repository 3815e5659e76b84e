"""Chapter 3's §2.5 variants (experiments/ch3.py): parsed with clear errors, and traced, so that a variant
row of a mixed batch equals a run whose config makes the same choices directly."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.config import ConfigError
from imjax.experiments import ch3
from imjax.systems import dopamine as d

EVERY_CHOICE = ("hand_radius=0.25+fovea_radius=0.25+mouth=-4:-3:-2.3:-1.7+carry=snap+grasp_error=noise"
                "+off_retina=clip+touch_flag=rbf+predictor_displacement=before_noise")


def test_variants_parse_and_bad_ones_are_named():
    assert ch3.parse_variant("default") == {}
    assert ch3.parse_variant("hand_radius=0+carry=snap") == {"hand_radius": 0.0, "carry": "snap"}
    assert ch3.parse_variant("mouth=-4:-3:-2.3:-1.7")["mouth"] == (-4.0, -3.0, -2.3, -1.7)
    for bad, words in (("hand_radius=2", "out of range"), ("radius=1", "name=value"), ("carry=glue", "not allowed"),
                       ("fovea_radius=big", "expected a number"), ("mouth=0:-1:0:1", "x0 < x1"),
                       ("mouth=1:2:3", "4 items"), ("carry=snap+carry=rigid", "twice")):
        with pytest.raises(ConfigError, match=words):  # the config's own field rules, the variant named
            ch3.Ch3Config(variants=(bad,)).validate()
    with pytest.raises(ConfigError, match="each value may appear once"):
        ch3.Ch3Config(variants=("default", "default")).validate()


def test_a_traced_variant_equals_the_config_that_makes_its_choices():
    """One program, three rows of one key: the default, a variant changing every §2.5 choice, and the
    default variant of a config whose fields make those choices. After 300 steps the variant's row equals
    the direct config's bit for bit, and differs from the default's."""
    base = dict(setups=(1,), conditions=("intrinsic",), replications=1)
    mixed = ch3.Ch3Config(variants=("default", EVERY_CHOICE), **base)
    direct = ch3.Ch3Config(world=ch3.Ch3World(hand_radius=0.25, fovea_radius=0.25, mouth=(-4.0, -3.0, -2.3, -1.7),
                                              carry="snap", off_retina="clip"),
                           learning=ch3.Ch3Learning(grasp_error="noise", touch_flag="rbf",
                                                     predictor_displacement="before_noise"), **base)
    rows = ch3.replication_table(mixed) + ch3.replication_table(direct)
    assert [r["variant"] for r in rows] == ["default", EVERY_CHOICE, "default"]
    assert len({str(jax.random.key_data(ch3.replication_key(mixed, r))) for r in rows}) == 1  # one key
    system = d.DopamineSystem(ch3.spec_of(mixed, 1), trials_per_segment=1000)
    params = jax.tree.map(lambda *x: jnp.stack(x), *[ch3.params_of(c, r["condition"], r["reward_eat"], r["variant"])
                                                     for c, r in zip((mixed, mixed, direct), rows)])
    keys = jnp.stack([jax.random.key_data(ch3.replication_key(mixed, r)) for r in rows])

    @jax.jit
    def run(keys, params):
        st = jax.vmap(lambda k, p: system.init(jax.random.wrap_key_data(k), p))(keys, params)
        return jax.lax.fori_loop(0, 300, lambda _, s: jax.vmap(system.train_step)(s, params), st)

    st = run(keys, params)
    for leaf in jax.tree.leaves(st):
        np.testing.assert_array_equal(np.asarray(leaf)[1], np.asarray(leaf)[2])
    assert not np.array_equal(np.asarray(st.arm.actor_w[0]), np.asarray(st.arm.actor_w[1]))
    assert int(st.trials_done[1]) >= 7  # 300 steps: at least 7 trials of ≤ 40 steps, so resets were crossed

"""Building blocks of the fused kernels against the plain-JAX reference."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl

from imjax.kernels import threefry


def _keys(n):
    return [jax.random.key(s) for s in range(n)] + [jax.random.split(jax.random.key(7), n)[i] for i in range(n)]


def test_threefry_equals_jax_random_bit_for_bit():
    for key in _keys(6):
        raw = jax.random.key_data(key)
        np.testing.assert_array_equal(threefry.split(raw, 3), jax.random.key_data(jax.random.split(key, 3)))
        np.testing.assert_array_equal(threefry.random_bits(raw, 35), jax.random.bits(key, (35,)))
        np.testing.assert_array_equal(threefry.uniform(raw, 35), jax.random.uniform(key, (35,)))
        np.testing.assert_array_equal(threefry.uniform(raw, 64)[:35], jax.random.uniform(key, (35,)))


def test_threefry_inside_a_pallas_kernel():
    """Chained split + uniform in a kernel's loop (interpret mode) = the same chain with jax.random."""
    def kernel(key_ref, out_ref):
        def body(i, key):
            pair = threefry.split(key, 2)
            out_ref[i, :] = threefry.uniform(pair[1], 64)
            return pair[0]
        jax.lax.fori_loop(0, 8, body, key_ref[...])

    raw = jax.random.key_data(jax.random.key(11))
    got = pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8, 64), jnp.float32), interpret=True)(raw)
    key = jax.random.key(11)
    for i in range(8):
        key, sub = jax.random.split(key)
        np.testing.assert_array_equal(got[i, :35], jax.random.uniform(sub, (35,)))

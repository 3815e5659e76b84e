"""Threefry-2x32 random numbers from plain uint32 array operations (no jax.random primitive), equal
bit for bit to jax.random's default, partitionable threefry: for use inside Pallas kernels, where
jax.random's primitives do not lower. A key is its raw data, two uint32 words (jax.random.key_data).

Salmon et al. 2011 (Random123) Threefry-2x32 with 20 rounds, as in jax._src.random.threefry2x32:
split(key, n)[i] = threefry(key, (0, i)); random bits of shape (n,) = the xor of the two words of
threefry(key, (0, i)); uniform in [0, 1) = the top 23 bits as the mantissa of a float in [1, 2), minus 1.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax

ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
PARITY = 0x1BD11BDA


def _rotate_left(x, d: int):
    return lax.shift_left(x, jnp.uint32(d)) | lax.shift_right_logical(x, jnp.uint32(32 - d))


def threefry2x32(k1, k2, x1, x2):
    """The Threefry-2x32 hash of the counter words (x1, x2) under the key (k1, k2), all uint32."""
    ks = (k1, k2, k1 ^ k2 ^ jnp.uint32(PARITY))
    x1 = x1 + ks[0]
    x2 = x2 + ks[1]
    for i in range(5):
        for r in ROTATIONS[i % 2]:
            x1 = x1 + x2
            x2 = x1 ^ _rotate_left(x2, r)
        x1 = x1 + ks[(i + 1) % 3]
        x2 = x2 + ks[(i + 2) % 3] + jnp.uint32(i + 1)
    return x1, x2


def split2(k1, k2):
    """jax.random.split(key, 2) of the raw key (k1, k2): ((k1', k2'), (k1'', k2'')), scalars or arrays
    (elementwise over a batch of keys); no slicing, so it lowers in Pallas' Triton backend."""
    zero = jnp.zeros_like(k1)
    return threefry2x32(k1, k2, zero, zero), threefry2x32(k1, k2, zero, zero + jnp.uint32(1))


def split_at(k1, k2, i: int):
    """jax.random.split(key, n)[i] of the raw key (k1, k2) for any n > i: (k1', k2'), scalars or arrays."""
    zero = jnp.zeros_like(k1)
    return threefry2x32(k1, k2, zero, zero + jnp.uint32(i))


def split(key, n: int):
    """[n, 2] raw keys: jax.random.split(key, n) for the raw key data key [2] (uint32)."""
    i = lax.iota(jnp.uint32, n)
    b1, b2 = threefry2x32(key[0], key[1], jnp.zeros_like(i), i)
    return jnp.stack([b1, b2], axis=-1)


def random_bits(k1, k2, n: int):
    """[n] uint32: jax.random.bits(key, (n,)) for the raw key (k1, k2) (scalars)."""
    i = lax.iota(jnp.uint32, n)
    b1, b2 = threefry2x32(k1, k2, jnp.zeros_like(i), i)
    return b1 ^ b2


def uniform(k1, k2, n: int):
    """[n] float32 in [0, 1): jax.random.uniform(key, (n,)) for the raw key (k1, k2) (scalars)."""
    bits = lax.shift_right_logical(random_bits(k1, k2, n), jnp.uint32(9)) | jnp.uint32(0x3F800000)
    return jnp.maximum(0.0, lax.bitcast_convert_type(bits, jnp.float32) - 1.0)


def uniform_at(k1, k2, counters):
    """jax.random.uniform(key, (n,))[counters] for the raw key (k1, k2): the uniforms at chosen
    positions (uint32 counters of any shape), without drawing and slicing the whole vector."""
    b1, b2 = threefry2x32(k1, k2, jnp.zeros_like(counters), counters)
    bits = lax.shift_right_logical(b1 ^ b2, jnp.uint32(9)) | jnp.uint32(0x3F800000)
    return jnp.maximum(0.0, lax.bitcast_convert_type(bits, jnp.float32) - 1.0)


def normal_at(k1, k2, counters):
    """jax.random.normal(key, (n,))[counters] (float32) for the raw key (k1, k2): √2 erf⁻¹(u), u uniform on
    (nextafter(-1, 0), 1) as jax.random's _normal_real draws it (erf⁻¹ lowers in Pallas' Triton backend)."""
    lo = jnp.float32(np.nextafter(np.float32(-1.0), np.float32(0.0)))
    u = uniform_at(k1, k2, counters) * (jnp.float32(1.0) - lo) + lo
    return jnp.float32(np.sqrt(2.0)) * lax.erf_inv(jnp.maximum(lo, u))

"""Which primitives Pallas' Triton backend lowers, checked on the CPU without a GPU (see
docs/fused_segment_kernel.md). Usage: python scripts/triton_lowering_check.py"""

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

N = 128


def check(name, body):
    """Lower a kernel o = body(x_ref) on a [128] float32 input for the GPU; print OK or the refusal."""
    def kernel(x_ref, o_ref):
        o_ref[...] = body(x_ref)

    def f(x):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((N,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(x)

    try:
        jax.jit(f).trace(jnp.ones((N,), jnp.float32)).lower(lowering_platforms=("cuda",))
        print(f"{name:40s} OK")
    except Exception as e:  # noqa: BLE001 - the refusal is the result
        print(f"{name:40s} REFUSED: {str(e).splitlines()[0][:110]}")


def _iota(dtype=jnp.int32):
    return jax.lax.iota(dtype, N)


def _while(r):
    return jax.lax.while_loop(lambda c: c[0] < 10, lambda c: (c[0] + 1, c[1] * 1.01), (0, r[...]))[1]


def _dynamic_slice(r):
    k = jnp.argmax(r[pl.ds(0, 8)]).astype(jnp.int32)
    return r[pl.ds(k * 16, 16)].repeat(8)


def _outer(r):
    return (r[pl.ds(0, 16)][:, None] * r[pl.ds(16, 8)][None, :]).reshape(N)


def _one_hot_take(r):
    return jnp.zeros((N,)) + jnp.sum(jax.nn.one_hot(3, 8)[:, None] * r[...].reshape(8, 16), axis=0).sum()


CASES = {
    "exp, sigmoid, clip": lambda r: jax.nn.sigmoid(jnp.exp(jnp.clip(r[...], 0, 1))),
    "sum / max reductions": lambda r: jnp.zeros((N,)) + jnp.sum(r[...]) + jnp.max(r[...]),
    "argmax / argmin": lambda r: jnp.zeros((N,)) + (jnp.argmax(r[...]) + jnp.argmin(r[...])).astype(jnp.float32),
    "cumsum": lambda r: jnp.cumsum(r[...]),
    "reshape (8, 16) and back": lambda r: (r[...].reshape(8, 16) * 2).reshape(N),
    "concatenate": lambda r: jnp.concatenate([r[pl.ds(0, 64)], r[pl.ds(64, 64)]]),
    "integer // and %": lambda r: (_iota() // 10 + _iota() % 10).astype(jnp.float32),
    "outer product (16, 1) * (1, 8)": _outer,
    "dynamic ref slice pl.ds(k * 16, 16)": _dynamic_slice,
    "while_loop with an array carry": _while,
    "where": lambda r: jnp.where(r[...] > 0.5, r[...], 0.0),
    "one-hot take over 8 rows": _one_hot_take,
    "erfinv (normal samples)": lambda r: jax.scipy.special.erfinv(r[...] * 0.5),
    "bitcast uint32 -> float32": lambda r: jax.lax.bitcast_convert_type(_iota(jnp.uint32) | jnp.uint32(0x3F800000),
                                                                          jnp.float32),
    "integer_pow, sqrt": lambda r: jnp.sqrt(r[...] ** 2),
    "static index of an array value": lambda r: jnp.zeros((N,)) + r[...][5],
}

if __name__ == "__main__":
    for name, body in CASES.items():
        check(name, body)

"""Whether per-lane row gathers and scatters (ref[idx, :] with an index array) lower in Pallas' Triton backend,
checked on the CPU: the building block of a kernel with replications on the lanes (docs/fused_segment_kernel.md)."""
import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt


def lower(kernel, outs, *args, interpret=False):
    f = pl.pallas_call(kernel, out_shape=outs, interpret=interpret, compiler_params=plt.CompilerParams(num_warps=4))
    try:
        if interpret:
            jax.jit(f)(*args)
        else:
            jax.jit(f).trace(*args).lower(lowering_platforms=("cuda",))
        return "ok"
    except Exception as e:
        return "FAIL " + str(e).split("\n")[0][:200]

W = jnp.arange(8 * 32 * 128, dtype=jnp.float32).reshape(8 * 32, 128)  # rows = (task, rep) x 128 features
k = jnp.arange(32, dtype=jnp.int32) % 8
# 1. gather rows per lane: out[r, :] = W[k[r]*32 + r, :]
def g1(w_ref, k_ref, o_ref):
    idx = k_ref[...] * 32 + jax.lax.iota(jnp.int32, 32)
    o_ref[...] = w_ref[idx, :]
print("gather rows w[idx, :]", lower(g1, jax.ShapeDtypeStruct((32, 128), jnp.float32), W, k))
print("  interpret", lower(g1, jax.ShapeDtypeStruct((32, 128), jnp.float32), W, k, interpret=True))
# 2. scatter rows
def g2(w_ref, k_ref, o_ref):
    idx = k_ref[...] * 32 + jax.lax.iota(jnp.int32, 32)
    o_ref[...] = jnp.zeros((8 * 32, 128), jnp.float32)
    o_ref[idx, :] = jnp.ones((32, 128), jnp.float32)
print("scatter rows o[idx, :] = v", lower(g2, jax.ShapeDtypeStruct((8 * 32, 128), jnp.float32), W, k))
# 3. gather with 2-D index arrays
def g3(w_ref, k_ref, o_ref):
    idx = (k_ref[...] * 32 + jax.lax.iota(jnp.int32, 32))[:, None]
    col = jax.lax.iota(jnp.int32, 128)[None, :]
    o_ref[...] = w_ref[idx, col]
print("gather w[idx2d, col2d]", lower(g3, jax.ShapeDtypeStruct((32, 128), jnp.float32), W, k))
f = pl.pallas_call(g1, out_shape=jax.ShapeDtypeStruct((32, 128), jnp.float32), interpret=True)
got = f(W, k)
idx = k * 32 + jnp.arange(32)
print("gather values equal:", bool((got == W[idx]).all()))

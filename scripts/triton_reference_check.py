"""Which reference functions (imjax/core, envs) lower unchanged in a Pallas Triton kernel, checked on the CPU
(see docs/fused_segment_kernel.md). Usage: PYTHONPATH=. python scripts/triton_reference_check.py"""

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.core import actor_critic, indexing, selector, signals
from imjax.envs import arm2d


def check(name, fn, *args):
    def kernel(*refs):
        ins, o = refs[:-1], refs[-1]
        vals = [r[...] for r in ins]
        o[...] = jnp.zeros((8,), jnp.float32) + jnp.sum(jnp.asarray(fn(*vals), jnp.float32))
    def f(*xs):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), jnp.float32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(*xs)
    try:
        jax.jit(f).trace(*args).lower(lowering_platforms=("cuda",)); print(f"{name:45s} OK")
    except Exception as e:
        print(f"{name:45s} REFUSED: {str(e).splitlines()[0][:100]}")

f32 = jnp.float32
q8 = jnp.ones((8,), f32); s = jnp.ones((), f32); k = jnp.zeros((), jnp.int32)
check("selector.draw_from_uniform (8 tasks)", lambda u, q: selector.draw_from_uniform(u, q, 0.1), s, q8)
check("selector.update (EMA of task k)", lambda q, kk, x: selector.update(q, kk, x, 0.3, 1.0), q8, k, s)
h = signals.history_init(8, 32)
print("history leaves", [x.shape for x in jax.tree.leaves(h)])
check("signals.history_push + pei (window 32)", lambda *hs: signals.pei(signals.history_push(jax.tree.unflatten(jax.tree.structure(h), hs[:-2]), hs[-2], hs[-1], True), hs[-2], 0), *jax.tree.leaves(h), k, s)
u16 = jnp.ones((16, 2), f32); c2 = jnp.ones((2,), f32)
check("arm2d.start_from_uniform (16 candidates)", lambda u, c: arm2d.start_from_uniform(u, c, 1.0), u16, c2)
check("arm2d.move / touches", lambda q, d, c: arm2d.touches(arm2d.move(q, d), c, 1.0), c2, c2, c2)
ex = actor_critic.init(128, 2, n_experts=8)
check("actor_critic.select (k of 8, padded 128)", lambda *e: actor_critic.select(actor_critic.ExpertState(*e), k).critic_w, *ex)
check("indexing.take (one-hot, [8,2])", lambda a, kk: indexing.take(a, kk), jnp.ones((8, 2), f32), k)
check("actor_critic.actor_output (2x128 dot)", lambda w, b, c, ft: actor_critic.actor_output(actor_critic.ExpertState(w, b, c), ft), jnp.ones((2, 128), f32), jnp.ones((2,), f32), jnp.ones((128,), f32), jnp.ones((128,), f32))

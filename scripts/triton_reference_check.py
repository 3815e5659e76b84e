"""Which reference functions (imjax/core, envs) lower unchanged in a Pallas Triton kernel, checked on the
CPU (see docs/fused_segment_kernel.md). Usage: PYTHONPATH=. python scripts/triton_reference_check.py"""

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from imjax.core import actor_critic, indexing, selector, signals
from imjax.envs import arm2d

F32 = jnp.float32


def check(name, fn, *args):
    """Lower a kernel that applies fn to its inputs' values (summed into an [8] output) for the GPU."""
    def kernel(*refs):
        ins, out = refs[:-1], refs[-1]
        out[...] = jnp.zeros((8,), F32) + jnp.sum(jnp.asarray(fn(*[r[...] for r in ins]), F32))

    def f(*xs):
        return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((8,), F32),
                              compiler_params=pltriton.CompilerParams(num_warps=4))(*xs)

    try:
        jax.jit(f).trace(*args).lower(lowering_platforms=("cuda",))
        print(f"{name:45s} OK")
    except Exception as e:  # noqa: BLE001 - the refusal is the result
        print(f"{name:45s} REFUSED: {str(e).splitlines()[0][:100]}")


def main() -> None:
    q8, s, k = jnp.ones((8,), F32), jnp.ones((), F32), jnp.zeros((), jnp.int32)
    check("selector.draw_from_uniform (8 tasks)", lambda u, q: selector.draw_from_uniform(u, q, 0.1), s, q8)
    check("selector.update (EMA of task k)", lambda q, kk, x: selector.update(q, kk, x, 0.3, 1.0), q8, k, s)
    history = signals.history_init(8, 32)
    tree = jax.tree.structure(history)

    def push_and_pei(*xs):
        h = signals.history_push(jax.tree.unflatten(tree, xs[:-2]), xs[-2], xs[-1], True)
        return signals.pei(h, xs[-2], 0)

    check("signals.history_push + pei (window 32)", push_and_pei, *jax.tree.leaves(history), k, s)
    u16, c2 = jnp.ones((16, 2), F32), jnp.ones((2,), F32)
    check("arm2d.start_from_uniform (16 candidates)", lambda u, c: arm2d.start_from_uniform(u, c, 1.0), u16, c2)
    check("arm2d.move / touches", lambda q, d, c: arm2d.touches(arm2d.move(q, d), c, 1.0), c2, c2, c2)
    experts = actor_critic.init(128, 2, n_experts=8)
    check("actor_critic.select (k of 8, padded 128)",
          lambda *e: actor_critic.select(actor_critic.ExpertState(*e), k).critic_w, *experts)
    check("indexing.take (one-hot, [8, 2])", lambda a, kk: indexing.take(a, kk), jnp.ones((8, 2), F32), k)
    one = actor_critic.init(128, 2)
    check("actor_critic.actor_output (2 × 128 dot)",
          lambda w, b, c, ft: actor_critic.actor_output(actor_critic.ExpertState(w, b, c), ft),
          *one, jnp.ones((128,), F32))


if __name__ == "__main__":
    main()

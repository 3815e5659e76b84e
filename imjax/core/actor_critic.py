"""Actor-critic expert with continuous states and actions (models.md §1.2).

Actor o_j = σ(b_j + Σ_i a_i w_ji); command o^n = clip(o + noise, 0, 1); critic V = Σ_i a_i w_i;
TD error δ = R + γ V_t - V_{t-1}; Δw_i = η_c δ a_i; Δw_ji = η_a δ (o^n_j - o_j) o_j (1 - o_j) a_i
(eqs. 3.3, 3.8). The biases b_j stay at 0: eq. 3.8 updates only the input weights (§1.2); the variant
``learn_bias`` updates them with a_i = 1 (the earlier default). Several experts are stacked on a leading
axis and addressed by index.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class ExpertState(NamedTuple):
    """Weights of one expert (or of a stack of experts with a leading expert axis)."""

    actor_w: jnp.ndarray  # [n_out, n_feat]
    actor_b: jnp.ndarray  # [n_out]
    critic_w: jnp.ndarray  # [n_feat]


class ExpertParams(NamedTuple):
    """Numbers of an expert (traced, so they can be swept)."""

    gamma: jnp.ndarray
    lr_critic: jnp.ndarray
    lr_actor: jnp.ndarray
    learn_bias: jnp.ndarray  # bool: the variant of §1.2 whose actor biases learn with input 1 (default False)


def init(n_feat: int, n_out: int, n_experts: int | None = None) -> ExpertState:
    """All weights start at 0 (§1.2). With n_experts, a stack [n_experts, ...]."""
    lead = () if n_experts is None else (n_experts,)
    return ExpertState(
        actor_w=jnp.zeros(lead + (n_out, n_feat), jnp.float32),
        actor_b=jnp.zeros(lead + (n_out,), jnp.float32),
        critic_w=jnp.zeros(lead + (n_feat,), jnp.float32),
    )


def select(stack: ExpertState, k: jnp.ndarray) -> ExpertState:
    """Expert k of a stack."""
    return jax.tree.map(lambda a: a[k], stack)


def put(stack: ExpertState, k: jnp.ndarray, expert: ExpertState) -> ExpertState:
    """The stack with expert k replaced (a row write, not a copy of the whole stack under jit)."""
    return jax.tree.map(lambda a, e: a.at[k].set(e), stack, expert)


def actor_output(expert: ExpertState, feat: jnp.ndarray) -> jnp.ndarray:
    """o = σ(b + W a) -> [n_out]."""
    return jax.nn.sigmoid(expert.actor_b + expert.actor_w @ feat)


def value(expert: ExpertState, feat: jnp.ndarray) -> jnp.ndarray:
    """V = w · a (linear critic, no bias)."""
    return expert.critic_w @ feat


def noisy_command(o: jnp.ndarray, noise: jnp.ndarray) -> jnp.ndarray:
    """o^n = clip(o + noise, 0, 1)."""
    return jnp.clip(o + noise, 0.0, 1.0)


def td_error(reward, value_prev, value_next, terminal, gamma) -> jnp.ndarray:
    """δ = R + γ V_t - V_{t-1}, with V_t = 0 on a terminal step (§1.2)."""
    return reward + gamma * jnp.where(terminal, 0.0, value_next) - value_prev


def update(expert: ExpertState, feat, o, o_noisy, delta, params: ExpertParams, gate=1.0) -> ExpertState:
    """One TD update of critic and actor from the features/outputs of the judged step (§1.2).

    gate (0/1) scales the whole update: 0 leaves the expert unchanged (masked replication).
    """
    d = gate * delta
    grad_out = (o_noisy - o) * o * (1.0 - o)  # [n_out]
    return ExpertState(
        actor_w=expert.actor_w + params.lr_actor * d * grad_out[:, None] * feat[None, :],
        actor_b=jnp.where(params.learn_bias, expert.actor_b + params.lr_actor * d * grad_out, expert.actor_b),
        critic_w=expert.critic_w + params.lr_critic * d * feat,
    )


ACTOR_BIAS_MODES = ("fixed", "learned")  # §1.2: fixed at 0 (eq. 3.8), or the earlier default's learned bias


def params(gamma: float, lr_critic: float, lr_actor: float, actor_bias: str = "fixed") -> ExpertParams:
    """ExpertParams of a config's numbers as float32 arrays (actor_bias: one of ACTOR_BIAS_MODES)."""
    if actor_bias not in ACTOR_BIAS_MODES:
        raise ValueError(f"actor_bias: one of {ACTOR_BIAS_MODES}, got {actor_bias!r}")
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return ExpertParams(f(gamma), f(lr_critic), f(lr_actor), jnp.asarray(actor_bias == "learned"))

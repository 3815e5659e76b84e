"""Chapter 5 (SPEC.md §4): decoupled (DS) vs coupled (CS) goal and expert selection on the iCub.

A run holds the systems of ``systems`` × ``replications``; each system is one vmapped group, and
both groups advance in the same while_loop (one control step per iteration), then each
replication is tested (§4.4) every ``trials_per_segment`` trials.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from imjax.config import ConfigError, field, require_whole_segments
from imjax.core import actor_critic
from imjax.engine.plan import Plan
from imjax.engine.segment import segment_test_keys, train_until_done
from imjax.envs import icub_reach
from imjax.systems import icub_goal_expert as ge

SYSTEMS = ("DS", "CS")


@dataclass(frozen=True)
class Ch5Protocol:
    trials: int = field(20_000, range=(1, None), doc="training trials per replication (§4.4)")
    trials_per_segment: int = field(500, range=(1, None), doc="training trials between tests (§4.4)")
    test_trials_per_goal: int = field(100, range=(0, None), doc="test trials per goal, learning off (§4.4)")
    max_steps: int = field(800, range=(1, None), doc="steps before a time-out: 800 × 0.05 s = 40 s (§4.1)")

    def validate(self):
        require_whole_segments(self.trials, self.trials_per_segment)


@dataclass(frozen=True)
class Ch5World:
    backend: str = field("kinematic", choices=("kinematic", "dynamic"), doc="§4.1: kinematic (default) or mjx.step")
    sphere_centres: tuple[tuple[float, float, float], ...] = field(icub_reach.SPHERE_CENTRES,
                                                                   doc="[D] 4 sphere centres (m, root frame)")
    sphere_radius: float = field(icub_reach.SPHERE_RADIUS, range=(0.005, 0.2))
    tau_v: float = field(0.15, range=(1e-3, None), doc="[D] velocity response time constant (s)")
    max_velocity: float = field(1.0, range=(1e-3, None), doc="[D] joint velocity range ± (rad/s)")

    def validate(self):
        if len(self.sphere_centres) != 4:
            raise ConfigError(f"world.sphere_centres: need 4 spheres, got {len(self.sphere_centres)}")


@dataclass(frozen=True)
class Ch5Learning:
    gamma: float = field(0.99, range=(0.0, 1.0))
    lr_critic: float = field(0.02, range=(0.0, None))
    lr_actor: float = field(0.4, range=(0.0, None))
    tau_goal: float = field(0.008, range=(1e-6, None))
    alpha_goal: float = field(0.35, range=(0.0, 1.0))
    tau_expert: float = field(0.05, range=(1e-6, None))
    alpha_expert: float = field(0.35, range=(0.0, 1.0))
    predictor_lr: float = field(0.05, range=(0.0, 1.0), doc="TP η (§4.2)")
    pei_window: int = field(40, range=(1, None))
    noise_scale: float = field(2.0, range=(0.0, None), doc="S of §1.5")
    noise_smoothing: float = field(0.08, range=(0.0, 1.0))
    competence_smoothing: float = field(0.0005, range=(0.0, 1.0))


@dataclass(frozen=True)
class Ch5Engine:
    checkpoint_every: int = field(5, range=(1, None), doc="segments between checkpoints")


@dataclass(frozen=True)
class Ch5Config:
    experiment: str = field("ch5", choices=("ch5",))
    seed: int = field(0, range=(0, 2**31 - 1))
    systems: tuple[str, ...] = field(SYSTEMS, choices=SYSTEMS)
    replications: int = field(20, range=(1, None), doc="replications per system (§4.4)")
    protocol: Ch5Protocol = field(Ch5Protocol())
    world: Ch5World = field(Ch5World())
    learning: Ch5Learning = field(Ch5Learning())
    engine: Ch5Engine = field(Ch5Engine())

    def validate(self):
        if len(set(self.systems)) != len(self.systems):
            raise ConfigError("systems: each system may appear once")


def params_of(cfg: Ch5Config) -> ge.GoalExpertParams:
    lc = cfg.learning
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return ge.GoalExpertParams(
        expert=actor_critic.ExpertParams(f(lc.gamma), f(lc.lr_critic), f(lc.lr_actor)), tau_goal=f(lc.tau_goal),
        alpha_goal=f(lc.alpha_goal), tau_expert=f(lc.tau_expert), alpha_expert=f(lc.alpha_expert),
        predictor_lr=f(lc.predictor_lr), noise_scale=f(lc.noise_scale), noise_smoothing=f(lc.noise_smoothing),
        competence_smoothing=f(lc.competence_smoothing))


def world_of(cfg: Ch5Config) -> icub_reach.ICubReach:
    w = cfg.world
    return icub_reach.ICubReach(icub_reach.WorldParams(tau_v=w.tau_v, max_velocity=w.max_velocity, backend=w.backend,
                                                       sphere_centres=w.sphere_centres, sphere_radius=w.sphere_radius))


def build_systems(cfg: Ch5Config, world=None) -> dict[str, ge.GoalExpertSystem]:
    world = world if world is not None else world_of(cfg)
    p = cfg.protocol
    return {name: ge.GoalExpertSystem(ge.GoalExpertSpec(decoupled=name == "DS", max_steps=p.max_steps,
                                                        pei_window=cfg.learning.pei_window), world, p.trials_per_segment)
            for name in cfg.systems}


def make_segment_fn(systems: dict[str, ge.GoalExpertSystem], trials_per_segment: int, test_trials: int):
    def segment(states, inputs, segment_index):
        states = {g: s._replace(trials_done=jnp.zeros_like(s.trials_done),
                                block=jax.vmap(lambda _: systems[g].block_init())(s.trials_done))
                  for g, s in states.items()}

        def step(c):
            return {g: jax.vmap(systems[g].train_step)(s, inputs[g]) for g, s in c.items()}

        states = train_until_done(states, step, trials_per_segment)
        metrics = {}
        for g, s in states.items():
            b = s.block
            m = {"trial_goal": b.goal, "trial_expert": b.expert, "trial_success": b.success, "trial_steps": b.steps,
                 "trial_signal": b.signal, "steps": b.active_steps, "goal_q": s.goal_q,
                 # CS has 4 experts and no expert selector: padded to DS's 8 columns (zeros)
                 "expert_q": jnp.pad(s.expert_q, ((0, 0), (0, 0), (0, 2 * ge.N_JOINTS - s.expert_q.shape[-1])))}
            if test_trials > 0:
                m["test_success"] = jax.vmap(lambda st, k, p: systems[g].test_success(st, k, p, test_trials))(
                    s, segment_test_keys(s.test_key, segment_index), inputs[g])
            metrics[g] = m
        return states, metrics

    return segment


def replication_key(seed: int, system: str, rep: int) -> jax.Array:
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), SYSTEMS.index(system)), rep)


def build_plan(cfg: Ch5Config) -> Plan:
    systems = build_systems(cfg)
    table, groups, inputs, keys = [], {}, {}, {}
    params = params_of(cfg)
    for name in cfg.systems:
        groups[name] = list(range(len(table), len(table) + cfg.replications))
        table += [{"system": name, "rep": r} for r in range(cfg.replications)]
        inputs[name] = jax.tree.map(lambda a: jnp.broadcast_to(a, (cfg.replications,) + a.shape), params)
        keys[name] = jnp.stack([jax.random.key_data(replication_key(cfg.seed, name, r)) for r in range(cfg.replications)])

    def init_state(inputs_, keys_):
        return {g: jax.vmap(lambda kd, p: systems[g].init(jax.random.wrap_key_data(kd), p))(keys_[g], inputs_[g])
                for g in inputs_}

    p = cfg.protocol
    return Plan(name="ch5", n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment,
                groups=groups, n_rows=len(table), init_fn=init_state, init_args=(inputs, keys), inputs=inputs,
                segment_fn=make_segment_fn(systems, p.trials_per_segment, p.test_trials_per_goal), table=table)

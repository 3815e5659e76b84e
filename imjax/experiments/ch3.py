"""Chapter 3 (models.md §2): the dopamine model. An eye and a 2-DoF arm learn to foveate, touch, grasp and
eat food, driven by the reward of eating plus the temporary intrinsic reinforcements of event predictors.

A run holds set-ups × conditions × eating rewards Re × replications. Each (set-up, condition) is one
vmapped group (their programs differ: set-up 2 has the distractor's inputs and predictor, the condition
decides which reinforcements count); Re is traced, so the Re sweep runs inside each group's program.
Every ``trials_per_segment`` trials each replication is tested (§2.4: TEST_MEASURES of
systems/dopamine.py over ``test_trials`` trials, learning off, noise on).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from imjax.config import ConfigError, field, require_whole_segments
from imjax.core import actor_critic
from imjax.engine import store
from imjax.engine.plan import Plan, grouped_plan
from imjax.envs import eye_arm
from imjax.systems import dopamine as d

SETUPS = (1, 2)


@dataclass(frozen=True)
class Ch3Protocol:
    trials: int = field(500_000, range=(1, None), doc="trials per replication (§2.4)")
    trials_per_segment: int = field(500, range=(1, None), doc="training trials between tests (§2.4)")
    test_trials: int = field(50, range=(1, None), doc="test trials, learning off, noise on [D] (§2.4)")
    max_steps: int = field(40, range=(1, None), doc="steps before a time-out (§2.1)")

    def validate(self):
        require_whole_segments(self.trials, self.trials_per_segment)


@dataclass(frozen=True)
class Ch3World:
    hand_radius: float = field(0.10, range=(0.0, 1.0), doc="[D] touch at hand + food radius (§2.1, §2.5: 0.10 / 0 / 0.25)")
    fovea_radius: float = field(0.5, range=(0.0, 2.0), doc="[D] fovea overlap at fovea + food radius (§2.5)")
    mouth: tuple[float, float, float, float] = field((-4.0, -3.0, -1.3, -0.7),
                                                     doc="[D] x0, x1, y0, y1 (§2.5: or y one unit lower)")
    carry: str = field("rigid", choices=eye_arm.CARRY_MODES, doc="[D] held food keeps its offset, or snaps to the hand")
    off_retina: str = field("zero", choices=d.OFF_RETINA_MODES, doc="[D] the arm's input with the hand off the retina")


@dataclass(frozen=True)
class Ch3Learning:
    gamma: float = field(0.9, range=(0.0, 1.0))
    lr_critic: float = field(0.02, range=(0.0, 1.0))
    lr_actor: float = field(0.2, range=(0.0, 1.0))
    eye_noise: float = field(0.02, range=(0.0, 1.0), doc="half-width of the eye's uniform output noise")
    arm_noise: float = field(0.2, range=(0.0, 1.0), doc="half-width of the arm's uniform output noise")
    predictor_gamma: float = field(0.7, range=(0.0, 1.0), doc="γ_p (§2.3)")
    predictor_lr: float = field(0.00008, range=(0.0, 1.0), doc="η_p (§2.3)")
    grasp_cost: float = field(0.0001, range=(0.0, None))
    grasp_error: str = field("binary", choices=d.GRASP_ERRORS, doc="[D] the grasp unit's o^n (§2.2)")
    touch_flag: str = field("copies", choices=d.TOUCH_FLAG_MODES, doc="[D] the touch flag's coding (§2.2)")


@dataclass(frozen=True)
class Ch3Engine:
    checkpoint_every: int = field(20, range=(1, None), doc="segments between checkpoints")


@dataclass(frozen=True)
class Ch3Config:
    experiment: str = field("ch3", choices=("ch3",))
    seed: int = field(0, range=(0, 2**31 - 1))
    setups: tuple[int, ...] = field(SETUPS, choices=SETUPS, doc="1: food only; 2: with the distractor")
    conditions: tuple[str, ...] = field(d.CONDITIONS, choices=d.CONDITIONS)
    reward_eat: tuple[float, ...] = field((15.0,), range=(0.0, None), doc="Re values, a traced sweep axis (§2.4)")
    replications: int = field(10, range=(1, None), doc="replications per set-up, condition and Re (§2.4)")
    protocol: Ch3Protocol = field(Ch3Protocol())
    world: Ch3World = field(Ch3World())
    learning: Ch3Learning = field(Ch3Learning())
    engine: Ch3Engine = field(Ch3Engine())

    def validate(self):
        for name in ("setups", "conditions", "reward_eat"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ConfigError(f"{name}: each value may appear once")


def spec_of(cfg: Ch3Config, setup: int, condition: str) -> d.DopamineSpec:
    w = cfg.world
    world = eye_arm.EyeArmParams(mouth=w.mouth, distractor=setup == 2, fovea_radius=w.fovea_radius,
                                 hand_radius=w.hand_radius, carry=w.carry, max_steps=cfg.protocol.max_steps)
    return d.DopamineSpec(world=world, condition=condition, touch_flag=cfg.learning.touch_flag,
                          off_retina=w.off_retina, grasp_error=cfg.learning.grasp_error)


def params_of(cfg: Ch3Config, reward_eat: float) -> d.DopamineParams:
    lc = cfg.learning
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return d.DopamineParams(actor_critic.ExpertParams(f(lc.gamma), f(lc.lr_critic), f(lc.lr_actor)), f(lc.eye_noise),
                            f(lc.arm_noise), f(lc.predictor_gamma), f(lc.predictor_lr), f(reward_eat), f(lc.grasp_cost))


def group_name(setup: int, condition: str) -> str:
    return f"setup{setup}-{condition}"


def replication_key(cfg: Ch3Config, row: dict) -> jax.Array:
    k = jax.random.fold_in(jax.random.key(cfg.seed), SETUPS.index(row["setup"]))
    k = jax.random.fold_in(k, d.CONDITIONS.index(row["condition"]))
    return jax.random.fold_in(jax.random.fold_in(k, row["re_index"]), row["rep"])


def build_plan(cfg: Ch3Config) -> Plan:
    p = cfg.protocol
    rows = [{"setup": s, "condition": c, "reward_eat": re, "re_index": i, "rep": r}
            for s in cfg.setups for c in cfg.conditions for i, re in enumerate(cfg.reward_eat)
            for r in range(cfg.replications)]
    return grouped_plan(
        "ch3", rows, group_of=lambda row: group_name(row["setup"], row["condition"]),
        system_of=lambda g, members: d.DopamineSystem(spec_of(cfg, members[0]["setup"], members[0]["condition"]),
                                                      p.trials_per_segment),
        inputs_of=lambda row: params_of(cfg, row["reward_eat"]), key_of=lambda row: replication_key(cfg, row),
        n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment, test_trials=p.test_trials)


def describe(cfg: Ch3Config, plan: Plan) -> str:
    return (f"[ch3] {plan.n_rows} replications (set-ups {list(cfg.setups)} × {len(cfg.conditions)} conditions × "
            f"Re {list(cfg.reward_eat)} × {cfg.replications}), {cfg.protocol.trials:,} trials each")


def compact(cfg: Ch3Config, metrics: dict, table: list[dict]) -> dict:
    """What the chapter-3 report reads, packed without loss (engine/store.py): the test measures, each
    training trial's eaten flag and steps, the event reinforcements per step."""
    parts = store.pack("test_success", metrics["test_success"])
    for name in ("trial_eaten", "trial_steps", "reward_events_per_step"):
        parts.update(store.pack(name, metrics[name]))
    return parts

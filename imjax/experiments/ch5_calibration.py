"""Chapter-5 calibration (models.md §4.1; issue 16): how long one arm's single expert, trained only on one
sphere, takes to touch it with 95% success, for candidate sphere centres near the sagittal plane.

The coupled system (CS) with one goal mapped to the chosen arm is exactly "a single chapter-5 expert on
one sphere" (reward 1 on touch, random starts touching nothing, §1.5's noise); the candidate's centre is
traced per replication (GoalExpertParams.spheres), so every candidate × replication of an arm is one
vmapped group: two groups, two compilations. Success is the training success in blocks of
``block_trials`` trials [D]; a replication's score is the trial count at the end of its first block at ≥
the threshold. Candidates: a grid of centres with |y| ≤ 0.10 m inside the box both fingertips reach,
kept when each arm's fingertip gets inside the sphere in some of ``reach_samples`` random configurations.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np

from imjax.analysis.scores import meets
from imjax.config import ConfigError, field
from imjax.engine import store
from imjax.engine.plan import Plan, RunPolicy, grouped_plan
from imjax.experiments import ch5
from imjax.systems import icub_goal_expert as ge

ARMS = ("right", "left")


@dataclass(frozen=True)
class Ch5CalibrationConfig:
    experiment: str = field("ch5_calibration", choices=("ch5_calibration",))
    seed: int = field(0, range=(0, 2**31 - 1))
    replications: int = field(4, range=(1, None), doc="replications per candidate and arm (≥ 4, issue 16)")
    max_trials: int = field(10_000, range=(1, None))
    block_trials: int = field(100, range=(1, None), doc="[D] training-success block")
    threshold: float = field(0.95, range=(0.0, 1.0))
    x: tuple[float, ...] = field((-0.36, -0.30, -0.24), range=(-0.45, -0.11), doc="candidate x (m, root frame)")
    y: tuple[float, ...] = field((-0.10, -0.05, 0.0, 0.05, 0.10), range=(-0.10, 0.10), doc="candidate y: |y| ≤ 0.10 m")
    z: tuple[float, ...] = field((0.10, 0.16, 0.22, 0.28), range=(-0.25, 0.49), doc="candidate z")
    reach_samples: int = field(40_000, range=(100, None), doc="random configurations per arm of the reach check")
    protocol: ch5.Ch5Protocol = field(ch5.Ch5Protocol())
    world: ch5.Ch5World = field(ch5.Ch5World(sphere_centres=((-0.30, 0.0, 0.20),)))
    learning: ch5.Ch5Learning = field(ch5.Ch5Learning())

    def validate(self):
        if self.max_trials % self.block_trials:
            raise ConfigError(f"max_trials ({self.max_trials}) must be a whole number of blocks of {self.block_trials}")
        if len(self.world.sphere_centres) != 1:
            raise ConfigError("world.sphere_centres: one placeholder sphere (each candidate replaces it)")


def grid(cfg: Ch5CalibrationConfig) -> list[tuple[float, float, float]]:
    return [(x, y, z) for x, y, z in itertools.product(cfg.x, cfg.y, cfg.z)]


def reachable_by_both(cfg: Ch5CalibrationConfig, world, centres) -> list[bool]:
    """Whether each arm's fingertip gets inside each sphere in one of cfg.reach_samples uniform random
    configurations of the joint box (models.md §4.1: each sphere reachable by both arms)."""
    rng = np.random.default_rng(cfg.seed)
    lo, hi = np.asarray(world.lo), np.asarray(world.hi)
    q = rng.uniform(lo, hi, size=(cfg.reach_samples, lo.size)).astype(np.float32)
    tips = np.asarray(jax.jit(jax.vmap(world.fingertips))(jnp.asarray(q)))  # [samples, 2 arms, 3]
    c = np.asarray(centres, float)
    d = np.linalg.norm(tips[:, :, None, :] - c[None, None], axis=-1).min(axis=0)  # [2 arms, candidates]
    return list(np.all(d < cfg.world.sphere_radius, axis=0))


def candidates(cfg: Ch5CalibrationConfig, world) -> list[tuple[float, float, float]]:
    """The grid's centres that both arms of the world reach."""
    g = grid(cfg)
    return [c for c, ok in zip(g, reachable_by_both(cfg, world, g)) if ok]


def systems_of(cfg: Ch5CalibrationConfig, world) -> dict[str, ge.GoalExpertSystem]:
    """Each arm's one-goal CS (its sphere traced per replication)."""
    return {arm: ge.GoalExpertSystem(ge.GoalExpertSpec(goal_arms=(i,), decoupled=False, experts_per_arm=1,
                                                       max_steps=cfg.protocol.max_steps, pei_window=cfg.learning.pei_window),
                                     world, cfg.block_trials)
            for i, arm in enumerate(ARMS)}


def build_plan(cfg: Ch5CalibrationConfig) -> Plan:
    """Two groups (right arm, left arm): every candidate × replication, the one-goal CS on that arm."""
    world = ch5.world_of(cfg)
    cands = candidates(cfg, world)
    if not cands:
        raise ConfigError("ch5_calibration: no candidate of the grid is reachable by both arms")
    systems = systems_of(cfg, world)
    params = ch5.params_of(cfg)
    rows = [{"candidate": i, "x": c[0], "y": c[1], "z": c[2], "arm": arm, "rep": r}
            for i, c in enumerate(cands) for arm in ARMS for r in range(cfg.replications)]
    return grouped_plan(
        "ch5_calibration", rows, group_of=lambda row: row["arm"],
        system_of=lambda arm, _: ch5.GoalExpertGroup(systems[arm], 1),
        inputs_of=lambda row: params._replace(spheres=jnp.asarray([[row["x"], row["y"], row["z"]]], jnp.float32)),
        key_of=lambda row: jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(
            jax.random.key(cfg.seed), row["candidate"]), ARMS.index(row["arm"])), row["rep"]),
        n_segments=cfg.max_trials // cfg.block_trials, trials_per_segment=cfg.block_trials, test_trials=0,
        **ch5.step_engine(systems))


def describe(cfg: Ch5CalibrationConfig, plan: Plan) -> str:
    n = plan.n_rows // (2 * cfg.replications)
    return (f"[ch5 calibration] {n} of {len(grid(cfg))} candidates reachable by both arms × 2 arms × "
            f"{cfg.replications} replications, up to {cfg.max_trials:,} trials")


def policy(cfg: Ch5CalibrationConfig) -> RunPolicy:
    """A checkpoint every 10 blocks; the run stops once every replication has had a block ≥ threshold."""

    def every_replication_reached(metrics) -> bool:
        s = metrics["trial_success"]
        return bool(np.all(meets(s.sum(axis=2, dtype=np.int64), s.shape[2], Fraction(cfg.threshold)).any(axis=1)))

    return RunPolicy(10, every_replication_reached)


def compact(cfg: Ch5CalibrationConfig, metrics: dict, table: list[dict]) -> dict:
    """The calibration report reads each training trial's success (engine/store.py packs them)."""
    return store.pack("trial_success", metrics["trial_success"])

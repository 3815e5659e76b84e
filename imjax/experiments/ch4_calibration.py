"""Chapter-4 calibration (models.md §3.1): how long a single expert, trained only on one object,
takes to reach 95% success, for many candidate objects (candidates × replications vmapped).

The coupled system with one task and no predictor is exactly "a single expert on one object", so
the calibration reuses it. Success is the training success in blocks of ``block_trials`` trials
[D]; the score of a replication is the trial count at the end of its first block at ≥ 95%.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np

from imjax.analysis.scores import meets
from imjax.config import field
from imjax.engine import store
from imjax.engine.plan import Plan, RunPolicy, grouped_plan
from imjax.envs import arm2d
from imjax.experiments import ch4
from imjax.systems.coupled_arm import SIGNAL_RND, ArmTaskSpec, CoupledArmSystem


@dataclass(frozen=True)
class CalibrationConfig:
    experiment: str = field("ch4_calibration", choices=("ch4_calibration",))
    seed: int = field(0, range=(0, 2**31 - 1))
    replications: int = field(8, range=(1, None))
    max_trials: int = field(100_000, range=(1, None))
    block_trials: int = field(100, range=(1, None), doc="[D] training-success block")
    threshold: float = field(0.95, range=(0.0, 1.0))
    radius: float = field(1.0, range=(0.01, 4.0))
    distances: tuple[float, ...] = field((2.5, 4.0, 5.5, 7.0, 7.6), range=(0.0, 8.0),
                                         doc="candidate distances from the shoulder")
    angle_step_deg: float = field(22.5, range=(1.0, 180.0), doc="candidate direction spacing")
    angle_offset_deg: float = field(0.0, range=(0.0, 360.0), doc="direction of the first candidate of each ring")
    extra_centres: tuple[tuple[float, float], ...] = field((), doc="further candidates (x, y)")
    expert: ch4.ExpertConfig = field(ch4.ExpertConfig())
    max_steps: int = field(20, range=(1, None))


def reachable(x: float, y: float) -> bool:
    """True when some (α, β) in [0°, 180°]² puts the hand at (x, y)."""
    d = math.hypot(x, y)
    if d > 2 * arm2d.SEGMENT_LENGTH:
        return False
    beta = 2 * math.acos(min(1.0, d / (2 * arm2d.SEGMENT_LENGTH)))
    alpha = math.atan2(y, x) - beta / 2
    alpha = (alpha + 2 * math.pi) % (2 * math.pi)
    return alpha <= math.pi + 1e-9


def candidates(cfg: CalibrationConfig) -> list[tuple[float, float]]:
    """Candidate centres on a polar grid whose centre is reachable, plus extra_centres."""
    out = []
    n_ang = int(round(360 / cfg.angle_step_deg))
    for d in cfg.distances:
        for i in range(n_ang):
            phi = math.radians(cfg.angle_offset_deg + i * cfg.angle_step_deg)
            x, y = round(d * math.cos(phi), 3), round(d * math.sin(phi), 3)
            if reachable(x, y):
                out.append((x, y))
    return out + [tuple(c) for c in cfg.extra_centres]


def build_plan(cfg: CalibrationConfig) -> Plan:
    """One group: every candidate × replication, a single expert (the coupled system with one task and
    no predictor) on its candidate object; training success per block, no tests."""
    rows = [{"candidate": i, "x": c[0], "y": c[1], "rep": r} for i, c in enumerate(candidates(cfg))
            for r in range(cfg.replications)]
    system = ch4.ArmGroup(CoupledArmSystem(ArmTaskSpec(n_tasks=1, max_steps=cfg.max_steps), ("none",)))
    params = ch4.system_params(ch4.Ch4Config(expert=cfg.expert), ch4.Replication("RND", -1, float("nan"), 0))
    assert int(params.signal) == SIGNAL_RND
    return grouped_plan(
        "ch4_calibration", rows, group_of=lambda _: "none", system_of=lambda *_: system,
        inputs_of=lambda row: ch4.GroupInputs(params, arm2d.ObjectLayout(jnp.asarray([[row["x"], row["y"]]], jnp.float32),
                                                                          jnp.asarray(cfg.radius, jnp.float32))),
        key_of=lambda row: jax.random.fold_in(jax.random.fold_in(jax.random.key(cfg.seed), row["candidate"]), row["rep"]),
        n_segments=cfg.max_trials // cfg.block_trials, trials_per_segment=cfg.block_trials, test_trials=0)


def describe(cfg: CalibrationConfig, plan: Plan) -> str:
    """The line `imjax run` prints before the run."""
    return f"[calibration] {plan.n_rows // cfg.replications} candidates × {cfg.replications} replications"


def policy(cfg: CalibrationConfig) -> RunPolicy:
    """A checkpoint every 50 blocks; the run stops once every replication has had a block ≥ threshold."""

    def every_replication_reached(metrics) -> bool:
        s = metrics["train_successes"][..., 0]
        return bool(np.all(meets(s, cfg.block_trials, Fraction(cfg.threshold)).any(axis=1)))

    return RunPolicy(50, every_replication_reached)


def compact(cfg: CalibrationConfig, metrics: dict, table: list[dict]) -> dict:
    """The calibration report reads the training successes per block (engine/store.py packs them)."""
    return store.pack("train_successes", metrics["train_successes"])

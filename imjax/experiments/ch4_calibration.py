"""Chapter-4 calibration (SPEC.md §3.1): how long a single expert, trained only on one object,
takes to reach 95% success, for many candidate objects (candidates × replications vmapped).

The coupled system with one task and no predictor is exactly "a single expert on one object", so
the calibration reuses it. Success is the training success in blocks of ``block_trials`` trials
[D]; the score of a replication is the trial count at the end of its first block at ≥ 95%.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from imjax.config import field
from imjax.engine.plan import Plan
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
            phi = math.radians(i * cfg.angle_step_deg)
            x, y = round(d * math.cos(phi), 3), round(d * math.sin(phi), 3)
            if reachable(x, y):
                out.append((x, y))
    return out + [tuple(c) for c in cfg.extra_centres]


def build_plan(cfg: CalibrationConfig) -> tuple[Plan, list[tuple[float, float]]]:
    cands = candidates(cfg)
    spec = ArmTaskSpec(n_tasks=1, max_steps=cfg.max_steps)
    system = CoupledArmSystem(spec, ("none",))
    rows = [{"candidate": i, "x": c[0], "y": c[1], "rep": r} for i, c in enumerate(cands)
            for r in range(cfg.replications)]
    base = ch4.Ch4Config(expert=cfg.expert)
    row0 = ch4.Replication("RND", -1, float("nan"), 0)
    p = ch4.system_params(base, row0)
    assert int(p.signal) == SIGNAL_RND
    n = len(rows)
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), p)
    layout = arm2d.ObjectLayout(jnp.asarray([[[r["x"], r["y"]]] for r in rows], jnp.float32),
                                jnp.full((n,), cfg.radius, jnp.float32))
    inputs = {"none": ch4.GroupInputs(params, layout)}
    keys = {"none": jnp.stack([jax.random.key_data(jax.random.fold_in(jax.random.fold_in(
        jax.random.key(cfg.seed), r["candidate"]), r["rep"])) for r in rows])}

    def init_state(inputs_, keys_):
        inp = inputs_["none"]
        return {"none": jax.vmap(lambda kd, lay, pp: system.init(jax.random.wrap_key_data(kd), lay, pp))(
            keys_["none"], inp.layout, inp.params)}

    plan = Plan(name="ch4_calibration", n_segments=cfg.max_trials // cfg.block_trials,
                trials_per_segment=cfg.block_trials, groups={"none": list(range(n))}, n_rows=n,
                init_fn=init_state, init_args=(inputs, keys), inputs=inputs,
                segment_fn=ch4.make_segment_fn({"none": system}, cfg.block_trials, 0), table=rows)
    return plan, cands


def trials_to_threshold(successes: np.ndarray, block_trials: int, threshold: float, cap: int) -> np.ndarray:
    """successes [rows, blocks] (successes per block) -> trials at the first block ≥ threshold (cap if none)."""
    rate = successes / block_trials
    hit = rate >= threshold
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    return np.where(first >= 0, (first + 1) * block_trials, cap)


def stop_when_all_reached(cfg: CalibrationConfig):
    def should_stop(metrics) -> bool:
        s = metrics["train_successes"][..., 0]
        return bool(np.all((s / cfg.block_trials >= cfg.threshold).any(axis=1)))
    return should_stop

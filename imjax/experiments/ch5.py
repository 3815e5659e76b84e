"""Chapter 5 (models.md §4): decoupled (DS) vs coupled (CS) goal and expert selection on the iCub.

A run holds the systems of ``systems`` × ``replications``; each system is one vmapped group, and
both groups advance in the same while_loop (one control step per iteration), then each
replication is tested (§4.4) every ``trials_per_segment`` trials.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from imjax.config import ConfigError, field, require_whole_segments
from imjax.core import actor_critic, signals
from imjax.engine import store
from imjax.engine.plan import Plan, grouped_plan
from imjax.envs import icub_reach
from imjax.kernels import ch5_step, dispatch
from imjax.systems import icub_goal_expert as ge

SYSTEMS = ("DS", "CS")


@dataclass(frozen=True)
class Ch5Protocol:
    trials: int = field(20_000, range=(1, None), doc="training trials per replication (§4.4)")
    trials_per_segment: int = field(500, range=(1, None), doc="training trials between tests (§4.4)")
    test_trials_per_goal: int = field(100, range=(1, None), doc="test trials per goal, learning off (§4.4)")
    max_steps: int = field(800, range=(1, None), doc="steps before a time-out: 800 × 0.05 s = 40 s (§4.1)")

    def validate(self):
        require_whole_segments(self.trials, self.trials_per_segment)


@dataclass(frozen=True)
class Ch5World:
    backend: str = field(icub_reach.WorldParams.backend, choices=("kinematic", "dynamic"),
                         doc="§4.1: kinematic (default) or mjx.step")
    kinematics: str = field(icub_reach.WorldParams.kinematics, choices=icub_reach.KINEMATICS,
                            doc="the fingertips by mjx.kinematics (default) or by the closed form of the two "
                                "4-joint chains (robots/icub_fk.py, the same within 1e-6 m)")
    dynamic_limits: str = field(icub_reach.WorldParams.dynamic_limits, choices=icub_reach.DYNAMIC_LIMITS,
                                doc="the dynamic backend's joint limits: in mjx.step's solver (default) or out of it, "
                                    "the control step's clip alone (faster on a GPU; its own trajectories)")
    sphere_centres: tuple[tuple[float, float, float], ...] = field(icub_reach.SPHERE_CENTRES,
                                                                   doc="[D] sphere centres (m, root frame), one goal each")
    sphere_radius: float = field(icub_reach.SPHERE_RADIUS, range=(0.005, 0.2))
    tau_v: float = field(icub_reach.WorldParams.tau_v, range=(1e-3, None), doc="[D] velocity response time constant (s)")
    max_velocity: float = field(icub_reach.WorldParams.max_velocity, range=(1e-3, None),
                                doc="[D] joint velocity range ± (rad/s)")

    def validate(self):
        if not self.sphere_centres:
            raise ConfigError("world.sphere_centres: need at least one sphere")
        far = icub_reach.out_of_reach(self.sphere_centres, self.sphere_radius)
        if far:
            raise ConfigError(f"world.sphere_centres: sphere {far[0] + 1} at {self.sphere_centres[far[0]]} m is out of "
                              "reach of both arms (farther from each shoulder than its fingertip can get)")


@dataclass(frozen=True)
class Ch5Learning:
    gamma: float = field(0.99, range=(0.0, 1.0))
    lr_critic: float = field(0.02, range=(0.0, 1.0), doc="η_c (§4.2); at most 1")
    lr_actor: float = field(0.4, range=(0.0, 1.0), doc="η_a (§4.2); at most 1")
    actor_bias: str = field("fixed", choices=actor_critic.ACTOR_BIAS_MODES,
                            doc="§1.2: biases fixed at 0 (eq. 3.8); [D variant] learned with input 1, the earlier default")
    tau_goal: float = field(0.008, range=(1e-6, None))
    alpha_goal: float = field(0.35, range=(0.0, 1.0))
    tau_expert: float = field(0.05, range=(1e-6, None))
    alpha_expert: float = field(0.35, range=(0.0, 1.0))
    predictor_lr: float = field(0.05, range=(0.0, 1.0), doc="TP η (§4.2)")
    pei_window: int = field(40, range=(1, None))
    pei_mode: str = field("abs", choices=signals.PEI_MODES, doc="[D] PEI's sign (§1.4): abs | signed | positive")
    noise_scale: float = field(2.0, range=(0.0, None), doc="S of §1.5")
    noise_smoothing: float = field(0.08, range=(0.0, 1.0))
    competence_smoothing: float = field(0.0005, range=(0.0, 1.0))


@dataclass(frozen=True)
class Ch5Engine:
    checkpoint_every: int = field(5, range=(1, None), doc="segments between checkpoints")
    steps_per_iteration: int = field(1, range=(1, 64),
                                     doc="control steps per while_loop iteration (unrolled): fewer loop iterations, "
                                         "speed only (the same trials up to float rounding: XLA fuses the unrolled "
                                         "body differently)")


@dataclass(frozen=True)
class Ch5Config:
    experiment: str = field("ch5", choices=("ch5",))
    seed: int = field(0, range=(0, 2**31 - 1))
    systems: tuple[str, ...] = field(SYSTEMS, choices=SYSTEMS)
    replications: int = field(20, range=(1, None), doc="replications per system (§4.4)")
    experts_per_arm: int = field(ge.EXPERTS_PER_ARM, range=(1, None), doc="DS experts per arm (§4.2: 4 + 4; CS: one per goal)")
    protocol: Ch5Protocol = field(Ch5Protocol())
    world: Ch5World = field(Ch5World())
    learning: Ch5Learning = field(Ch5Learning())
    engine: Ch5Engine = field(Ch5Engine())

    def validate(self):
        if not self.systems:
            raise ConfigError("systems: name at least one system")
        if len(set(self.systems)) != len(self.systems):
            raise ConfigError("systems: each system may appear once")


def params_of(cfg: Ch5Config) -> ge.GoalExpertParams:
    lc = cfg.learning
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return ge.GoalExpertParams(
        expert=actor_critic.params(lc.gamma, lc.lr_critic, lc.lr_actor, lc.actor_bias), tau_goal=f(lc.tau_goal),
        alpha_goal=f(lc.alpha_goal), tau_expert=f(lc.tau_expert), alpha_expert=f(lc.alpha_expert),
        predictor_lr=f(lc.predictor_lr), noise_scale=f(lc.noise_scale), noise_smoothing=f(lc.noise_smoothing),
        competence_smoothing=f(lc.competence_smoothing),
        pei_mode=jnp.asarray(signals.PEI_MODES.index(lc.pei_mode), jnp.int32))


def world_of(cfg: Ch5Config, schedule: icub_reach.SphereSchedule | None = None) -> icub_reach.ICubReach:
    """The world of cfg.world; schedule: the spheres' (None: every sphere there, lit by every touch)."""
    w = cfg.world
    return icub_reach.ICubReach(icub_reach.WorldParams(tau_v=w.tau_v, max_velocity=w.max_velocity, backend=w.backend,
                                                       kinematics=w.kinematics, dynamic_limits=w.dynamic_limits,
                                                       sphere_centres=w.sphere_centres,
                                                       sphere_radius=w.sphere_radius, sphere_schedule=schedule))


def build_systems(cfg: Ch5Config, world=None) -> dict[str, ge.GoalExpertSystem]:
    world = world if world is not None else world_of(cfg)
    p = cfg.protocol
    return {name: ge.GoalExpertSystem(ge.GoalExpertSpec(goal_arms=world.params.same_side_arms(), decoupled=name == "DS",
                                                        experts_per_arm=cfg.experts_per_arm, max_steps=p.max_steps,
                                                        pei_window=cfg.learning.pei_window), world, p.trials_per_segment)
            for name in cfg.systems}


@dataclass(frozen=True)
class GoalExpertGroup:
    """A DS, CS or GRAIL system as the engine's GroupSystem (engine/segment.py): what a segment records
    (§4.4: each training trial's goal, expert, success, steps and IM signal, and the goals' own per-trial
    entries; the selectors' values and the goals' summary at the segment's end) and its test
    (test_trials trials per sphere). Groups of one run share array shapes: goal rows and expert columns
    are zero-padded to goal_rows × expert_columns (goal_rows 0: the system's own), and so are the
    goals' summary entries named goal_* (one row per goal)."""

    system: ge.GoalExpertSystem
    expert_columns: int
    goal_rows: int = 0

    def init(self, key, params):
        return self.system.init(key, params)

    def block_init(self):
        return self.system.block_init()

    def train_step(self, state, params, trials_per_segment):
        return self.system.train_step(state, params)

    def _pad(self, x, columns: int | None = None):
        """x [n_goals, ...] zero-padded to goal_rows rows (and its last axis to `columns`)."""
        widths = [(0, max(self.goal_rows - x.shape[0], 0))] + [(0, 0)] * (x.ndim - 1)
        if columns is not None:
            widths[-1] = (0, columns - x.shape[-1])
        return jnp.pad(x, widths)

    def segment_metrics(self, state) -> dict:
        b = state.block
        summary = self.system.goals.summary(state.memory)
        return {"trial_goal": b.goal, "trial_expert": b.expert, "trial_success": b.success, "trial_steps": b.steps,
                "trial_signal": b.signal, "steps": b.active_steps, "goal_q": self._pad(state.goal_q),
                "expert_q": self._pad(state.expert_q, self.expert_columns),
                **{f"trial_{k}": v for k, v in b.record.items()},
                **{k: self._pad(v) if k.startswith("goal_") else v for k, v in summary.items()}}

    def test(self, state, key, params, trials):
        return self.system.test_success(state, key, params, trials)


def replication_key(seed: int, system: str, rep: int) -> jax.Array:
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), SYSTEMS.index(system)), rep)


def build_plan(cfg: Ch5Config) -> Plan:
    """One group per system (DS, CS), each of cfg.replications replications with the same numbers."""
    systems = build_systems(cfg)
    columns = max(s.spec.n_experts for s in systems.values())
    params = params_of(cfg)
    p = cfg.protocol
    return grouped_plan(
        "ch5", [{"system": name, "rep": r} for name in cfg.systems for r in range(cfg.replications)],
        group_of=lambda row: row["system"], system_of=lambda g, _: GoalExpertGroup(systems[g], columns),
        inputs_of=lambda _: params, key_of=lambda row: replication_key(cfg.seed, row["system"], row["rep"]),
        n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment,
        test_trials=p.test_trials_per_goal, steps_per_iteration=cfg.engine.steps_per_iteration,
        **step_engine(systems, cfg.engine.steps_per_iteration))


def step_engine(systems: dict[str, ge.GoalExpertSystem], steps_per_iteration: int = 1) -> dict:
    """grouped_plan's trainer_of and engine record for the step kernel in force (ch5_step.step_kernel_setting:
    "auto" unless IMJAX_CH5_STEP_KERNEL says, resolved on the backend at hand): {} for the XLA loop. "pallas"
    for systems the kernel cannot run is a ConfigError naming why (before any compute)."""
    why = next(filter(None, (ch5_step.unsupported(s) for s in systems.values())), None)
    step_kernel = dispatch.resolve_step_kernel(ch5_step.step_kernel_setting(), jax.default_backend(),
                                               all(ch5_step.auto_takes(s) for s in systems.values()))
    if step_kernel == "xla":
        return {}
    if why is not None:
        raise ConfigError(f"{ch5_step.STEP_KERNEL_ENV} = 'pallas': {why}")
    return {"trainer_of": lambda groups: dispatch.ch5_pallas_trainer(groups, steps_per_iteration),
            "engine": {"step_kernel": step_kernel, "randoms": ch5_step.RANDOMS}}


def describe(cfg: Ch5Config, plan: Plan) -> str:
    """The line `imjax run` prints before the run."""
    return (f"[ch5] {plan.n_rows} replications ({', '.join(cfg.systems)}), {cfg.protocol.trials:,} trials each, "
            f"backend {cfg.world.backend}")


def compact(cfg: Ch5Config, metrics: dict, table: list[dict]) -> dict:
    """What the chapter-5 report reads, packed without loss (engine/store.py): test success per goal, each
    training trial's goal, expert, success and steps, and the expert selectors' values."""
    parts = store.pack("test_success", metrics["test_success"], cfg.protocol.test_trials_per_goal)
    for name in ("trial_goal", "trial_expert", "trial_success", "trial_steps", "expert_q"):
        parts.update(store.pack(name, metrics[name]))
    return parts

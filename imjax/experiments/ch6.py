"""Chapter 6 (models.md §5): GRAIL, which forms its own goals from the events its eye sees, against DS and
CS, which are given one goal per sphere.

Every system is a chapter-5 GoalExpertSystem with systems/grail.EventGoals (a touch of any sphere ends the
trial, §5.1): the GRAIL family forms its goals from events, DS and CS are given one per sphere. All of a
config's systems run as ONE vmapped group: its shapes are the largest system's (goal units, experts per
arm) and each replication's system is a traced ``Variant`` of it (systems/grail.SYSTEMS: which goal units
and experts take part, DS/GRAIL or CS, TP-PEI or TP-PE, goals given or formed). One group per system would
run each group's step one after the other in every loop iteration (measured on the 2-core CPU: the six
systems of exp. 1 as six groups cost 5.7× one group of as many replications). A test every
``trials_per_segment`` trials (§5.5). The three experiments of §5.5 are configs of this module
(configs/ch6_exp*.toml): they differ in systems, trials and the spheres' schedule.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from imjax.config import ConfigError, field
from imjax.engine import store
from imjax.engine.plan import Plan, grouped_plan
from imjax.envs import icub_reach
from imjax.experiments import ch5
from imjax.robots import icub_eye
from imjax.systems import grail
from imjax.systems import icub_goal_expert as ge

SYSTEMS = grail.SYSTEMS
NAMES = tuple(SYSTEMS)


@dataclass(frozen=True)
class Ch6World(ch5.Ch5World):
    sphere_centres: tuple[tuple[float, float, float], ...] = field(
        icub_reach.CALIBRATED_SPHERE_CENTRES, doc="[D] sphere centres (m, root frame): layout B of issue 16")
    neck_pitch: float = field(icub_eye.VISION_NECK_DEG["pitch"], range=(-40.0, 22.0),
                              doc="[D] the eye's fixed neck pitch (degrees, §5.1)")
    neck_yaw: float = field(icub_eye.VISION_NECK_DEG["yaw"], range=(-50.0, 50.0), doc="[D] the fixed neck yaw")
    appears_at: tuple[int, ...] = field((), range=(0, None),
                                        doc="per sphere, the trial from which it is there (§5.5 exp. 2); () all 0")
    active_from: tuple[int, ...] = field((), range=(0, None), doc="per sphere, the trial from which a touch lights it")
    light_probability: tuple[float, ...] = field((), range=(0.0, 1.0),
                                                 doc="per sphere, the chance a touch lights it (§5.5 exp. 3)")
    light_limit: tuple[int, ...] = field((), range=(0, None), doc="per sphere, it lights only its first K times (0: always)")
    counterbalance: tuple[int, ...] = field((), range=(0, None),
                                            doc="two spheres (indices) whose schedule entries trade places in the "
                                                "odd-numbered replications, positions fixed (§5.5 exp. 3); () none")

    def validate(self):
        super().validate()
        n = len(self.sphere_centres)
        for name in ("appears_at", "active_from", "light_probability", "light_limit"):
            if getattr(self, name) and len(getattr(self, name)) != n:
                raise ConfigError(f"world.{name}: one entry per sphere ({n}), got {len(getattr(self, name))}")
        pair = self.counterbalance
        if pair and (len(pair) != 2 or pair[0] == pair[1] or max(pair) >= n):
            raise ConfigError(f"world.counterbalance: two different sphere indices below {n}, got {list(pair)}")

    def schedule(self) -> icub_reach.SphereSchedule:
        always = icub_reach.SphereSchedule.always(len(self.sphere_centres))
        return icub_reach.SphereSchedule(self.appears_at or always.appears_at, self.active_from or always.active_from,
                                         self.light_probability or always.light_probability,
                                         self.light_limit or always.light_limit)


@dataclass(frozen=True)
class Ch6Learning(ch5.Ch5Learning):
    tau_goal_pe: float = field(0.01, range=(1e-6, None), doc="goal-selector τ with the TP-PE signal (§5.4)")


@dataclass(frozen=True)
class Ch6Config:
    experiment: str = field("ch6", choices=("ch6",))
    seed: int = field(0, range=(0, 2**31 - 1))
    systems: tuple[str, ...] = field(("GRAIL", "DS", "CS", "GRAIL4G", "GRAIL16Ex", "GRAIL32Ex"), choices=NAMES)
    replications: int = field(10, range=(1, None), doc="replications per system (§5.5)")
    shapes_of: tuple[str, ...] = field((), choices=NAMES, doc="systems, not run, whose goal units and experts the "
                                       "group's shapes cover too: a part of a run in its whole run's shapes, for "
                                       "`imjax merge` (the same trials either way)")
    protocol: ch5.Ch5Protocol = field(ch5.Ch5Protocol(trials=40_000))
    world: Ch6World = field(Ch6World())
    learning: Ch6Learning = field(Ch6Learning())
    engine: ch5.Ch5Engine = field(ch5.Ch5Engine())

    def validate(self):
        if not self.systems:
            raise ConfigError("systems: name at least one system")
        if len(set(self.systems)) != len(self.systems):
            raise ConfigError("systems: each system may appear once")
        given = [s for s in self.systems if not SYSTEMS[s].events]
        if given and self.world.schedule() != icub_reach.SphereSchedule.always(len(self.world.sphere_centres)):
            raise ConfigError(f"systems {given}: DS and CS are given one goal per sphere, all there and lit by every "
                              "touch (§5.5 exp. 1); a sphere schedule is for the GRAIL systems only")


def group_spec(cfg: Ch6Config) -> ge.GoalExpertSpec:
    """The shapes of the run's one group (systems/grail.group_spec), covering cfg.shapes_of too."""
    return grail.group_spec(cfg.systems + cfg.shapes_of, cfg.world.sphere_centres, cfg.protocol.max_steps,
                            cfg.learning.pei_window)


def params_of(cfg: Ch6Config, system: str, swapped: bool = False) -> ge.GoalExpertParams:
    """ch5's numbers and the system's Variant; the goal selector's τ is tau_goal_pe for a TP-PE system (§5.4);
    swapped: the replication's counterbalanced spheres trade schedules (world.counterbalance)."""
    variant = grail.system_variant(group_spec(cfg), system)._replace(roles_swapped=np.bool_(swapped))
    p = ch5.params_of(cfg)._replace(variant=jax.tree.map(jnp.asarray, variant))
    if SYSTEMS[system].signal == "PE":
        p = p._replace(tau_goal=jnp.asarray(cfg.learning.tau_goal_pe, jnp.float32))
    return p


def world_of(cfg: Ch6Config) -> icub_reach.ICubReach:
    return ch5.world_of(cfg, cfg.world.schedule())


def event_maps(cfg: Ch6Config):
    """[n_spheres, 60, 80] bool: each sphere's event map through the config's eye (§5.1)."""
    w = cfg.world
    return grail.eye_maps(w.sphere_centres, w.sphere_radius, {"pitch": w.neck_pitch, "yaw": w.neck_yaw})


def build_system(cfg: Ch6Config, world=None) -> ge.GoalExpertSystem:
    """The run's one system (group_spec's shapes, EventGoals); each replication's params name its Variant."""
    world = world if world is not None else world_of(cfg)
    goals = grail.EventGoals(event_maps(cfg), world.params.sphere_schedule, cfg.world.counterbalance)
    return ge.GoalExpertSystem(group_spec(cfg), world, cfg.protocol.trials_per_segment, goals)


def replication_key(seed: int, system: str, rep: int) -> jax.Array:
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), NAMES.index(system)), rep)


def build_group(cfg: Ch6Config) -> ch5.GoalExpertGroup:
    """The run's one group's system, as the engine steps it."""
    system = build_system(cfg)
    return ch5.GoalExpertGroup(system, system.spec.n_experts)


def replication_table(cfg: Ch6Config) -> list[dict]:
    """A row per system and replication; with world.counterbalance, "roles": "as configured" for the even-numbered
    replications, grail.SWAPPED for the odd ones (common keys: a replication's key does not depend on its roles)."""
    rows = [{"system": name, "rep": r} for name in cfg.systems for r in range(cfg.replications)]
    if cfg.world.counterbalance:
        rows = [r | {"roles": grail.SWAPPED if r["rep"] % 2 else "as configured"} for r in rows]
    return rows


def build_plan(cfg: Ch6Config) -> Plan:
    """One group of every system's cfg.replications replications (the module's docstring says why)."""
    group = build_group(cfg)
    p = cfg.protocol
    return grouped_plan(
        "ch6", replication_table(cfg),
        group_of=lambda row: "all", system_of=lambda g, _: group,
        inputs_of=lambda row: params_of(cfg, row["system"], row.get("roles") == grail.SWAPPED),
        key_of=lambda row: replication_key(cfg.seed, row["system"], row["rep"]),
        n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment,
        test_trials=p.test_trials_per_goal, steps_per_iteration=cfg.engine.steps_per_iteration,
        **ch5.step_engine({"all": group.system}, cfg.engine.steps_per_iteration))


def describe(cfg: Ch6Config, plan: Plan) -> str:
    """The line `imjax run` prints before the run."""
    return (f"[ch6] {plan.n_rows} replications ({', '.join(cfg.systems)}), {cfg.protocol.trials:,} trials each, "
            f"{len(cfg.world.sphere_centres)} spheres, backend {cfg.world.backend}")


COMPACT_TRIALS = ("trial_goal", "trial_expert", "trial_success", "trial_steps", "trial_sphere", "trial_lit",
                  "trial_winner", "trial_erm_from_irv")
COMPACT_SEGMENTS = ("expert_q", "goal_q", "goal_formed", "goal_erm_peak", "sphere_test_goal", "sphere_lit_count")


def compact(cfg: Ch6Config, metrics: dict, table: list[dict]) -> dict:
    """What the chapter-6 report reads, packed without loss (engine/store.py): test success per sphere,
    each training trial's record, and the selectors' values and level 1's summary per segment."""
    parts = store.pack("test_success", metrics["test_success"], cfg.protocol.test_trials_per_goal)
    for name in COMPACT_TRIALS + COMPACT_SEGMENTS:
        if name in metrics:
            parts.update(store.pack(name, metrics[name]))
    return parts

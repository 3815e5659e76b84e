"""GRAIL (models.md §5): the chapter-5 decoupled system whose goals it forms itself from what its eye sees.

``EventGoals`` is the ``Goals`` of systems/icub_goal_expert.py that makes a GoalExpertSystem GRAIL:
- a fingertip of the moving arm touching a present sphere ends the trial (§5.1); the touch lights the
  sphere as its schedule says (envs/icub_reach.light_spheres: from when, with what probability, for how
  many touches), and the spheres that light up make the step's event map (envs/vision.event_map);
- the event is first matched against the selected goal (the goal-matching signal, §5.3: the reward of
  the expert, the expert selector's reinforcement and the predictor's teaching input), then presented
  to level 1, which learns from it (core/goal_formation.learn, §5.2) [D: match, then learn];
- a goal unit not yet formed does not learn at levels 2-4 and its trials draw the expert uniformly
  (§5.4: "before any goal is formed, selections have no effect except which expert explores") [D];
- a test of sphere s selects, among the formed goals whose pattern matches s's event, the one whose
  pattern is closest to it (cosine) [D]; none: the sphere scores 0 (§5.5).
GRAIL4G and 16 or 32 experts are GoalExpertSpec settings (goal_units, experts_per_arm), not other code.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import backend, goal_formation, indexing, replications
from imjax.envs import icub_reach, vision
from imjax.systems import icub_goal_expert as ge


class SystemSetting(NamedTuple):
    """One chapter-6 system: GRAIL's goals from events or DS/CS's given goals, and its sizes."""

    events: bool  # GRAIL (goals formed from events, §5.2-5.4) or DS/CS (one goal per sphere, true touch)
    decoupled: bool  # DS and GRAIL: expert selection per goal; CS: goal g's own expert
    goal_units: int  # GRAIL's goal units (IR-V units); 0: one per sphere
    experts_per_arm: int
    signal: str  # the goal selector's IM signal: "PEI" or "PE" (§5.4, exp. 3)


N, M_PER_ARM = goal_formation.N_GOALS, ge.EXPERTS_PER_ARM  # §5.4: 10 goal units, 8 experts (half per arm)
SWAPPED = "swapped"  # a replication table's "roles" where Variant.roles_swapped is set (§5.5 exp. 3)
SYSTEMS = {
    "GRAIL": SystemSetting(True, True, N, M_PER_ARM, "PEI"),
    "GRAIL_PE": SystemSetting(True, True, N, M_PER_ARM, "PE"),  # exp. 3
    "GRAIL4G": SystemSetting(True, True, 4, M_PER_ARM, "PEI"),  # exp. 1: 4 goal units
    "GRAIL16Ex": SystemSetting(True, True, N, 2 * M_PER_ARM, "PEI"),  # exp. 1: 16 experts
    "GRAIL32Ex": SystemSetting(True, True, N, 4 * M_PER_ARM, "PEI"),  # exp. 1: 32 experts
    "DS": SystemSetting(False, True, 0, M_PER_ARM, "PEI"),
    "CS": SystemSetting(False, False, 0, M_PER_ARM, "PEI"),
}


def group_spec(systems, sphere_centres, max_steps: int, pei_window: int) -> ge.GoalExpertSpec:
    """The shapes of the one group that runs `systems` (names of SYSTEMS) on spheres at sphere_centres: the
    most goal units (DS, CS: one per sphere) and experts per arm among them."""
    settings = [SYSTEMS[s] for s in systems]
    goal_arms = tuple(icub_reach.same_side_arm(c) for c in sphere_centres)
    return ge.GoalExpertSpec(goal_arms=goal_arms, max_steps=max_steps, pei_window=pei_window, decoupled=True,
                             experts_per_arm=max(s.experts_per_arm for s in settings),
                             goal_units=max(s.goal_units or len(goal_arms) for s in settings))


def system_variant(spec: ge.GoalExpertSpec, system: str) -> ge.Variant:
    """`system` inside a group_spec's shapes (GoalExpertSpec.variant_of): DS and CS one goal per sphere, given."""
    s = SYSTEMS[system]
    return spec.variant_of(goal_units=s.goal_units or len(spec.goal_arms), experts_per_arm=s.experts_per_arm,
                           decoupled=s.decoupled, signal=s.signal, given_goals=not s.events)


# speed only (the same arrays): level 1 runs for only the replications that see an event in a step
# (EventGoals.step, replications.only_where), none in a quiet step; None: on where JAX's default backend is the
# CPU, off elsewhere. `imjax bench ch6` times the GRAIL step both ways: skipping quiet steps alone was 1.7-2.0×
# faster on the 2-core CPU and 1.17× slower on an H200 (its loop predicate goes to the host every step;
# docs/performance.md)
QUIET_STEP_SKIP: bool | None = None


class EventMemory(NamedTuple):
    goals: goal_formation.GoalMemory  # level 1: IR-V and ER-M weights
    spheres: icub_reach.SphereState  # present, lit this step, times lit
    trials: jnp.ndarray  # int32: training trials finished since the run's start (the schedule's clock)
    given: jnp.ndarray  # bool: a DS or CS replication in GRAIL's group (Variant.given_goals): goal g is
    # touching sphere g, every trial learns, level 1 stays as it started
    schedule: icub_reach.SphereSchedule  # the replication's, as [n_spheres] arrays (§5.5 exp. 3: two entries swapped)


class EventGoals:
    """GRAIL's goals from the event maps of the world's spheres (see the module's docstring).

    maps: [n_spheres, 60, 80] bool, each sphere's event map (vision.sphere_maps of the eye camera);
    schedule: the spheres' SphereSchedule; swap: two spheres whose schedule entries trade places in the
    replications whose Variant.roles_swapped is set (§5.5 exp. 3's counterbalanced roles; () none).
    """

    def __init__(self, maps, schedule: icub_reach.SphereSchedule, swap: tuple[int, ...] = ()):
        self.images = jnp.asarray(maps, bool)  # [n_spheres, 60, 80]
        self.maps = self.images.reshape(self.images.shape[0], -1)  # [n_spheres, n_pixels]
        self.schedule = schedule
        order = np.arange(self.n_spheres)
        if swap:
            order[list(swap)] = order[list(swap[::-1])]
        self.swapped_order = order.astype(np.int32)
        self.quiet_step_skip = backend.cpu_default(QUIET_STEP_SKIP)

    @property
    def n_spheres(self) -> int:
        return int(self.maps.shape[0])

    def scheduled(self, swapped) -> icub_reach.SphereSchedule:
        """The schedule a replication's spheres follow, as arrays: the world's, or (swapped) with the swap pair's
        entries traded; worked out once, at the replication's start."""
        order = jnp.where(swapped, jnp.asarray(self.swapped_order), jnp.arange(self.n_spheres, dtype=jnp.int32))
        return icub_reach.SphereSchedule(*(jnp.asarray(v)[order] for v in self.schedule))

    def init(self, key, n_goals, variant=None):
        """variant None: a GRAIL replication (goals formed from events), its spheres on the schedule as given."""
        schedule = self.scheduled(False if variant is None else variant.roles_swapped)
        spheres = icub_reach.spheres_at_trial(icub_reach.spheres_init(self.n_spheres), schedule, jnp.int32(0))
        given = False if variant is None else variant.given_goals
        # the IR-V units: GRAIL4G's 4 inside 10-unit shapes (DS and CS, whose level 1 never learns: all)
        active = None if variant is None else variant.goal_mask | variant.given_goals
        return EventMemory(goal_formation.init(key, int(self.maps.shape[1]), n_goals, active), spheres,
                           jnp.zeros((), jnp.int32), jnp.asarray(given, bool), schedule)

    def learns(self, memory: EventMemory, goal):
        return memory.given | goal_formation.goal_formed(memory.goals, goal)

    def step(self, memory: EventMemory, touches, arm, goal, key, active):
        """The step's touch, lighting, event map, goal matching and level-1 learning (§5.1-5.3).

        The event map, matching and learning run for only the replications that see an event this step
        (QUIET_STEP_SKIP): with a blank map no ER-M unit can reach 0.95 (v ≤ 0.3) and the gated learning
        changes nothing, so the others get the same arrays, bit for bit, as computing it for them."""
        touched = touches[arm] & memory.spheres.present
        given_achieved = indexing.take(touched, goal)
        u = jax.random.uniform(key, (self.n_spheres,))
        lit = icub_reach.light_spheres(memory.spheres, memory.schedule, touched, u, memory.trials)
        spheres = jax.tree.map(lambda a, b: jnp.where(active, a, b), lit, memory.spheres)  # idle: as it was
        event = jnp.any(spheres.lit) & active

        def level1(quiet_out, lit, event, given, given_achieved, goal):
            goals = quiet_out[1]
            event_map = vision.event_map(self.images, lit).reshape(-1)
            achieved = jnp.where(given, given_achieved, goal_formation.matched(goals, goal, event_map))
            goals, winner = goal_formation.learn(goals, event_map, gate=event & ~given)
            from_irv = jnp.max(jnp.where(event_map > 0, indexing.take(goals.v, winner), 0.0))
            return (achieved, goals, jnp.where(event, winner, -1).astype(jnp.int32),
                    jnp.where(event, from_irv, 0.0).astype(jnp.float32))

        quiet = (memory.given & given_achieved, memory.goals, jnp.int32(-1), jnp.float32(0.0))  # level1, no event
        operands = (spheres.lit, event, memory.given, given_achieved, goal)
        if self.quiet_step_skip:
            achieved, goals, winner, from_irv = replications.only_where(event, level1, quiet, *operands)
        else:
            achieved, goals, winner, from_irv = level1(quiet, *operands)
        record = {"sphere": jnp.where(jnp.any(touched), jnp.argmax(touched), -1).astype(jnp.int32),
                  "lit": event.astype(jnp.int32), "winner": winner, "erm_from_irv": from_irv}
        return achieved, jnp.any(touched), memory._replace(goals=goals, spheres=spheres), record

    def trial_record(self, n):
        zi = jnp.zeros((n,), jnp.int32)
        return {"sphere": zi, "lit": zi, "winner": zi, "erm_from_irv": jnp.zeros((n,), jnp.float32)}

    def next_trial(self, memory: EventMemory, end):
        trials = memory.trials + end.astype(jnp.int32)
        spheres = icub_reach.spheres_at_trial(memory.spheres, memory.schedule, trials)
        return memory._replace(spheres=jax.tree.map(lambda a, b: jnp.where(end, a, b), spheres, memory.spheres),
                               trials=trials)

    def erm_peaks(self, memory: EventMemory) -> jnp.ndarray:
        """[n_goals, n_spheres]: the largest ER-M activation when goal g is selected and sphere s lights up
        (max_j v_gj + 0.7 m_sj, §5.3); goal g matches s's event where it exceeds 0.95."""
        maps = self.maps.astype(jnp.float32)
        return jax.vmap(lambda g: jax.vmap(lambda m: jnp.max(goal_formation.erm_activation(memory.goals, g, m)))(maps))(
            jnp.arange(memory.goals.v.shape[0]))

    def test_goals(self, memory: EventMemory, peaks=None):
        """peaks: erm_peaks(memory) where the caller has them."""
        v = memory.goals.v
        maps = self.maps.astype(jnp.float32)
        peaks = self.erm_peaks(memory) if peaks is None else peaks
        usable = goal_formation.formed(memory.goals)[:, None] & (peaks > goal_formation.MATCH_THRESHOLD)
        norms = jnp.linalg.norm(v, axis=1)[:, None] * jnp.linalg.norm(maps, axis=1)[None, :]
        cosine = (v @ maps.T) / jnp.where(norms > 0, norms, 1.0)
        unit = jnp.argmax(jnp.where(usable, cosine, -jnp.inf), axis=0).astype(jnp.int32)
        own = jnp.arange(self.n_spheres, dtype=jnp.int32)  # DS, CS: the sphere's own goal
        return jnp.where(memory.given, own, unit), memory.given | jnp.any(usable, axis=0)

    def test_step(self, memory: EventMemory, touches, arm, sphere):
        touched = touches[arm] & memory.spheres.present
        return touched[sphere], jnp.any(touched)

    def summary(self, memory: EventMemory) -> dict:
        """What a segment records of level 1 at its end (goal_*: one row per goal): the formed goals, each
        (goal, sphere) pair's ER-M peak, the goal a test of each sphere selects (−1: none), the times
        each sphere lit up so far."""
        peaks = self.erm_peaks(memory)
        unit, valid = self.test_goals(memory, peaks)
        return {"goal_formed": goal_formation.formed(memory.goals), "goal_erm_peak": peaks,
                "sphere_test_goal": jnp.where(valid, unit, -1), "sphere_lit_count": memory.spheres.lit_count}


def eye_maps(centres, radius: float, neck: dict | None = None) -> np.ndarray:
    """[n_spheres, 60, 80] bool: each sphere's event map seen by the right eye with the neck at `neck`
    (default robots/icub_eye.VISION_NECK_DEG); every sphere present, so one hides what lies behind it [D]."""
    return np.asarray(vision.sphere_maps(vision.eye_camera(neck), jnp.asarray(centres, jnp.float32), radius))

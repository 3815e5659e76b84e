"""Chapter 4 (SPEC.md §3): which IM signal drives the learning of many skills.

A run is a set of conditions × predictor learning rates × replications. The predictor kind,
signal, rule, temperature and learning rate of a replication are data, so one compiled program
runs any mix of conditions, its sequential depth paid once. Replications are batched in groups
(``engine.grouping``): ``"single"`` (one vmapped group), ``"width"`` (the 2,500-wide SAP/KB
predictors apart from the rest) or ``"family"`` (one group per predictor family, the default on a
CPU). A group's training segment runs either as one XLA while_loop of vmapped steps or, with
``engine.step_kernel = "pallas"`` (the default on a GPU, with ``width`` groups), as one Pallas
kernel with one program per replication (imjax/kernels/ch4_segment.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.config import ConfigError, field, require_whole_segments
from imjax.core import actor_critic, signals
from imjax.engine.plan import Plan
from imjax.engine.segment import segment_test_keys, train_until_done
from imjax.envs import arm2d
from imjax.kernels import ch4_segment
from imjax.systems.coupled_arm import (
    SIGNAL_PE,
    SIGNAL_PEI,
    SIGNAL_RND,
    SIGNAL_TD,
    ArmTaskSpec,
    CoupledArmSystem,
    SystemParams,
    block_init,
)
from imjax.systems.predictor_families import KINDS, PredictorParams


class Condition(NamedTuple):
    name: str
    family: str  # predictor family: none, tp, sp, sap, kb
    signal: int  # SIGNAL_*
    td_rule: bool  # SP-TD / SAP-TD
    pei_mode: str | None = None  # None: the config's predictor.pei_mode


def _conditions() -> dict[str, Condition]:
    out = {}
    for sig_name, sig in (("PE", SIGNAL_PE), ("PEI", SIGNAL_PEI)):
        for pred, fam, td in (("KB", "kb", False), ("SAP", "sap", False), ("SP", "sp", False),
                              ("SAP-TD", "sap", True), ("SP-TD", "sp", True), ("TP", "tp", False)):
            name = f"{sig_name}-{pred}"
            out[name] = Condition(name, fam, sig, td)
    out["TD"] = Condition("TD", "none", SIGNAL_TD, False)
    out["RND"] = Condition("RND", "none", SIGNAL_RND, False)
    # PEI with an explicit mode (SPEC §1.4 [D]), e.g. "PEI-TP:signed", for the comparison of modes
    for c in list(out.values()):
        if c.signal == SIGNAL_PEI:
            for mode in signals.PEI_MODES:
                out[f"{c.name}:{mode}"] = c._replace(name=f"{c.name}:{mode}", pei_mode=mode)
    return out


CONDITIONS: dict[str, Condition] = _conditions()
ALL_CONDITION_NAMES = tuple(CONDITIONS)  # the index of a name here seeds its replications
CONDITION_NAMES = ALL_CONDITION_NAMES[:14]  # the study's 14 conditions
FAMILIES = ("none", "tp", "sp", "sap", "kb")
N_TASKS = 8

# Default object layout [D], chosen by the calibration experiment (results/ch4_calibration/,
# radius 1): tasks 0-1 easy (median 700 and 1,150 trials to 95%), 2-3 difficult (median 37,550
# and 33,050; every replication between 26,000 and 54,000), 4-7 outside the reachable set
# (centre farther than 8 + radius from the shoulder).
DEFAULT_CENTRES = (
    (7.021, 2.908), (7.9, 0.0), (-5.374, 5.374), (5.6, 5.6),
    (10.0, 3.0), (-10.0, 3.0), (6.0, 9.0), (-6.0, 9.0),
)


@dataclass(frozen=True)
class ProtocolConfig:
    trials: int = field(400_000, range=(1, None), doc="trials per replication (§3.5)")
    trials_per_segment: int = field(500, range=(1, None), doc="training trials between tests [D] (§3.5)")
    test_trials_per_task: int = field(50, range=(0, None), doc="test trials per task, learning off [D]")
    max_steps: int = field(20, range=(1, None), doc="steps before a time-out (§3.1)")

    def validate(self):
        require_whole_segments(self.trials, self.trials_per_segment)


@dataclass(frozen=True)
class WorldConfig:
    object_centres: tuple[tuple[float, float], ...] = field(
        DEFAULT_CENTRES, doc="[D] 8 object centres (x, y): 2 easy, 2 difficult, 4 unreachable, from the calibration")
    object_radius: float = field(1.0, range=(0.01, 4.0), doc="[D] object radius (units)")
    learnable_tasks: tuple[int, ...] = field((0, 1, 2, 3), range=(0, 7),
                                             doc="tasks whose mean test success defines the score")

    def validate(self):
        if len(self.object_centres) != N_TASKS:
            raise ConfigError(f"world.object_centres: need {N_TASKS} objects, got {len(self.object_centres)}")


@dataclass(frozen=True)
class ExpertConfig:
    gamma: float = field(0.9, range=(0.0, 1.0))
    lr_critic: float = field(0.08, range=(0.0, None))
    lr_actor: float = field(0.8, range=(0.0, None))
    noise: float = field(0.1, range=(0.0, 1.0), doc="half-width of the uniform command noise")


@dataclass(frozen=True)
class SelectorConfig:
    tau_pe: float = field(0.01, range=(1e-6, None))
    tau_pei: float = field(0.008, range=(1e-6, None))
    tau_td: float = field(0.01, range=(1e-6, None))
    alpha: float = field(0.35, range=(0.0, 1.0))
    alpha_td: float = field(0.25, range=(0.0, 1.0))


@dataclass(frozen=True)
class PredictorConfig:
    lrs: tuple[float, ...] = field((0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5),
                                   range=(0.0, 1.0), doc="[D] swept predictor learning rates η")
    gamma_td: float = field(0.99, range=(0.0, 1.0), doc="γ_p of SP-TD / SAP-TD")
    pei_window: int = field(40, range=(1, None), doc="T of PEI")
    pei_mode: str = field("abs", choices=signals.PEI_MODES, doc="[D] abs | signed | positive")


@dataclass(frozen=True)
class EngineConfig:
    checkpoint_every: int = field(20, range=(1, None), doc="segments between checkpoints")
    grouping: str = field("auto", choices=("auto", "single", "width", "family"),
                          doc="[D] single: all replications in one vmapped group (fewest kernels per step, "
                              "for GPUs); width: two groups, the 2,500-wide predictors (SAP, KB) and the rest; "
                              "family: one group per predictor family (narrowest state, 2× faster on a CPU); "
                              "auto: family on a CPU; on a GPU width with the Pallas step kernel, else single")
    step_kernel: str = field("auto", choices=("auto", "xla", "pallas"),
                             doc="[D] xla: the training loop as one lax.while_loop of vmapped steps (XLA); pallas: "
                                 "each group's training segment as one Pallas kernel, one program per replication "
                                 "(imjax/kernels/ch4_segment.py; off the GPU in interpret mode, for tests); auto: "
                                 "pallas on a GPU where the kernel supports the shapes (2.3x faster on an H100, "
                                 "docs/performance.md), xla elsewhere")
    steps_per_iteration: int = field(1, range=(1, 64),
                                     doc="[D] arm steps per while_loop iteration (unrolled): fewer loop "
                                         "iterations; the same trajectories up to float rounding (XLA fuses "
                                         "the unrolled body differently)")


@dataclass(frozen=True)
class Ch4Config:
    experiment: str = field("ch4", choices=("ch4",))
    seed: int = field(0, range=(0, 2**31 - 1))
    conditions: tuple[str, ...] = field(CONDITION_NAMES, choices=ALL_CONDITION_NAMES,
                                         doc="the 14 conditions; PEI-X:mode fixes PEI's mode")
    replications: int = field(20, range=(1, None), doc="replications per condition and learning rate")
    replications_no_predictor: int = field(180, range=(1, None), doc="replications of TD and RND")
    protocol: ProtocolConfig = field(ProtocolConfig())
    world: WorldConfig = field(WorldConfig())
    expert: ExpertConfig = field(ExpertConfig())
    selector: SelectorConfig = field(SelectorConfig())
    predictor: PredictorConfig = field(PredictorConfig())
    engine: EngineConfig = field(EngineConfig())

    def validate(self):
        if len(set(self.conditions)) != len(self.conditions):
            raise ConfigError("conditions: each condition may appear once")


class Replication(NamedTuple):
    """One row of the run's replication table."""

    condition: str
    lr_index: int  # -1 for conditions without a predictor
    lr: float  # nan without a predictor
    rep: int


def replication_table(cfg: Ch4Config) -> list[Replication]:
    rows = []
    for c in cfg.conditions:
        if CONDITIONS[c].family == "none":
            rows += [Replication(c, -1, float("nan"), r) for r in range(cfg.replications_no_predictor)]
        else:
            rows += [Replication(c, i, lr, r) for i, lr in enumerate(cfg.predictor.lrs)
                     for r in range(cfg.replications)]
    return rows


def replication_key(seed: int, row: Replication) -> jax.Array:
    """Key of a replication from (seed, condition, sweep index, replication) (DESIGN.md)."""
    key = jax.random.key(seed)
    key = jax.random.fold_in(key, ALL_CONDITION_NAMES.index(row.condition))
    key = jax.random.fold_in(key, row.lr_index + 1)
    return jax.random.fold_in(key, row.rep)


def system_params(cfg: Ch4Config, row: Replication) -> SystemParams:
    cond = CONDITIONS[row.condition]
    sel = cfg.selector
    tau = {SIGNAL_PE: sel.tau_pe, SIGNAL_PEI: sel.tau_pei, SIGNAL_TD: sel.tau_td, SIGNAL_RND: 1.0}[cond.signal]
    alpha = sel.alpha_td if cond.signal == SIGNAL_TD else sel.alpha
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return SystemParams(
        expert=actor_critic.ExpertParams(f32(cfg.expert.gamma), f32(cfg.expert.lr_critic), f32(cfg.expert.lr_actor)),
        noise=f32(cfg.expert.noise), signal=jnp.asarray(cond.signal, jnp.int32), tau=f32(tau), alpha=f32(alpha),
        pei_mode=jnp.asarray(signals.PEI_MODES.index(cond.pei_mode or cfg.predictor.pei_mode), jnp.int32),
        predictor=PredictorParams(kind=jnp.asarray(KINDS[cond.family], jnp.int32),
                                  lr=f32(0.0 if np.isnan(row.lr) else row.lr),
                                  td_rule=jnp.asarray(cond.td_rule), gamma=f32(cfg.predictor.gamma_td)))


def layout_of(cfg: Ch4Config) -> arm2d.ObjectLayout:
    return arm2d.ObjectLayout(jnp.asarray(cfg.world.object_centres, jnp.float32),
                              jnp.asarray(cfg.world.object_radius, jnp.float32))


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


class GroupInputs(NamedTuple):
    params: SystemParams
    layout: arm2d.ObjectLayout


def make_segment_fn(systems: dict[str, CoupledArmSystem], trials_per_segment: int, test_trials: int,
                    steps_per_iteration: int = 1, step_kernel: str = "xla"):
    """segment(states, inputs, segment_index) -> (states, metrics): train, then test (§3.5).

    states / inputs: dicts group -> batched pytrees (leading replication axis). All groups step
    together in one while_loop until every replication has finished its trials; each iteration
    does steps_per_iteration steps (a replication that has finished idles, unchanged). With
    step_kernel "pallas" each group trains in one Pallas kernel instead (ch4_segment.train_segment).
    """

    n_tasks = next(iter(systems.values())).spec.n_tasks

    def reset_block(st):
        blk = jax.vmap(lambda _: block_init(n_tasks))(st.trials_done)
        return st._replace(trials_done=jnp.zeros_like(st.trials_done), block=blk)

    def segment(states, inputs, segment_index):
        states = {g: reset_block(s) for g, s in states.items()}

        def step(c):
            return {g: jax.vmap(systems[g].train_step, in_axes=(0, 0, 0, None))(
                s, inputs[g].layout, inputs[g].params, trials_per_segment) for g, s in c.items()}

        if step_kernel == "pallas":
            states = {g: ch4_segment.train_segment(systems[g], st, inputs[g], trials_per_segment)
                      for g, st in states.items()}
        else:
            states = train_until_done(states, step, trials_per_segment, steps_per_iteration)
        metrics = {}
        for g, s in states.items():
            b = s.block
            n_sel = jnp.maximum(b.selections, 1).astype(jnp.float32)
            m = {"train_selections": b.selections, "train_successes": b.successes,
                 "signal_mean": b.signal_sum / n_sel, "prediction_mean": b.prediction_sum / n_sel,
                 "steps": b.steps}
            if test_trials > 0:
                test_keys = segment_test_keys(s.test_key, segment_index)
                m["test_success"] = jax.vmap(systems[g].test_success, in_axes=(0, 0, 0, 0, None))(
                    s.experts, test_keys, inputs[g].layout, inputs[g].params, test_trials)
            metrics[g] = m
        return states, metrics

    return segment


WIDE_FAMILIES = ("sap", "kb")  # predictors over the 10×10×5×5 state-action grid


def task_spec(cfg: Ch4Config) -> ArmTaskSpec:
    """The coupled system's static shapes of a chapter-4 config (§3)."""
    return ArmTaskSpec(n_tasks=N_TASKS, max_steps=cfg.protocol.max_steps, pei_window=cfg.predictor.pei_window)


def group_systems(spec: ArmTaskSpec, conditions: list[str], groups: dict[str, list[int]]) -> dict[str, CoupledArmSystem]:
    """Group name -> the coupled system its replications share: the predictor families of the group's
    conditions (conditions: each table row's condition name)."""
    return {g: CoupledArmSystem(spec, tuple({CONDITIONS[conditions[i]].family for i in idx})) for g, idx in groups.items()}


def resolve_engine(engine: EngineConfig, spec: ArmTaskSpec, backend: str) -> tuple[str, str]:
    """(step kernel, grouping) that "auto" stands for on this backend: on a GPU the Pallas kernel
    where it supports the shapes, with width groups; on a CPU the XLA loop, one group per family."""
    step_kernel = engine.step_kernel
    if step_kernel == "auto":
        supported = not ch4_segment.unsupported(CoupledArmSystem(spec, tuple(FAMILIES)))
        step_kernel = "pallas" if backend == "gpu" and supported else "xla"
    grouping = engine.grouping
    if grouping == "auto":
        grouping = "family" if backend == "cpu" else ("width" if step_kernel == "pallas" else "single")
    return step_kernel, grouping


def build_plan(cfg: Ch4Config, rows: list[Replication] | None = None) -> Plan:
    """The engine's plan of a chapter-4 run: groups, initial state, segment function, table.

    rows: the replications to run (default: the config's whole table).
    """
    spec = task_spec(cfg)
    rows = replication_table(cfg) if rows is None else rows
    layout = layout_of(cfg)
    step_kernel, grouping = resolve_engine(cfg.engine, spec, jax.default_backend())
    groups: dict[str, list[int]] = {}
    for i, row in enumerate(rows):
        family = CONDITIONS[row.condition].family
        name = {"single": "all", "width": "wide" if family in WIDE_FAMILIES else "narrow"}.get(grouping, family)
        groups.setdefault(name, []).append(i)
    systems = group_systems(spec, [r.condition for r in rows], groups)
    if step_kernel == "pallas":
        for system in systems.values():
            ch4_segment.check_supported(system)
    inputs = {}
    keys = {}
    for g, idx in groups.items():
        params = _stack([system_params(cfg, rows[i]) for i in idx])
        inputs[g] = GroupInputs(params, jax.tree.map(lambda a: jnp.broadcast_to(a, (len(idx),) + a.shape), layout))
        keys[g] = jnp.stack([jax.random.key_data(replication_key(cfg.seed, rows[i])) for i in idx])

    def init_group(g, key_data, inp):
        return jax.vmap(lambda kd, lay, p: systems[g].init(jax.random.wrap_key_data(kd), lay, p))(
            key_data, inp.layout, inp.params)

    def init_state(inputs_, keys_):
        return {g: init_group(g, keys_[g], inputs_[g]) for g in inputs_}

    return Plan(
        name="ch4", n_segments=cfg.protocol.trials // cfg.protocol.trials_per_segment,
        trials_per_segment=cfg.protocol.trials_per_segment, groups=groups, n_rows=len(rows),
        init_fn=init_state, init_args=(inputs, keys), inputs=inputs,
        segment_fn=make_segment_fn(systems, cfg.protocol.trials_per_segment, cfg.protocol.test_trials_per_task,
                                   cfg.engine.steps_per_iteration, step_kernel),
        table=[r._asdict() for r in rows],
        engine={"step_kernel": step_kernel, "grouping": grouping,
                **({"kernel_layouts": ch4_segment.layouts_text()} if step_kernel == "pallas" else {})})

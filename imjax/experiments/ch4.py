"""Chapter 4 (models.md §3): which IM signal drives the learning of many skills.

A run is a set of conditions × predictor learning rates × replications. The predictor kind,
signal, rule, temperature and learning rate of a replication are data, so one compiled program
runs any mix of conditions, its sequential depth paid once. Replications are batched in groups
(``engine.grouping``): ``"single"`` (one vmapped group), ``"width"`` (the 2,500-wide SAP/KB
predictors apart from the rest) or ``"family"`` (one group per predictor family, the default on a
CPU). A group's training segment runs either as one XLA while_loop of vmapped steps or, with
``engine.step_kernel = "pallas"`` (the default on a GPU, with ``width`` groups), as one Pallas
kernel with one program per replication (imjax/kernels/ch4_segment.py).

A condition may also be a user's own signal, ``"module:function"`` (core/user_signals.py, docs/add_a_signal.md),
with its predictor, selector numbers and parameters in a ``[[signals]]`` table; a list of values of a parameter
makes one condition per value (``function[name=value]``), all in the same program. User signals' replications
are groups of their own (``user-…``), trained by the XLA loop also where the built-in groups take the kernel.
"""

from __future__ import annotations

import itertools
import zlib
from collections import Counter
from dataclasses import dataclass
from functools import cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.config import ConfigError, field, require_whole_segments
from imjax.core import actor_critic, signals, user_signals
from imjax.engine import store
from imjax.engine.plan import Plan, grouped_plan
from imjax.envs import arm2d
from imjax.kernels import ch4_segment, dispatch
from imjax.systems.coupled_arm import (
    SIGNAL_PE,
    SIGNAL_PEI,
    SIGNAL_RND,
    SIGNAL_TD,
    SIGNAL_USER,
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
    # PEI with an explicit mode (models.md §1.4 [D]), e.g. "PEI-TP:signed", for the comparison of modes
    for c in list(out.values()):
        if c.signal == SIGNAL_PEI:
            for mode in signals.PEI_MODES:
                out[f"{c.name}:{mode}"] = c._replace(name=f"{c.name}:{mode}", pei_mode=mode)
    return out


CONDITIONS: dict[str, Condition] = _conditions()
ALL_CONDITION_NAMES = tuple(CONDITIONS)  # the index of a name here seeds its replications
CONDITION_NAMES = ALL_CONDITION_NAMES[:14]  # the study's 14 conditions
N_TASKS = 8

# a user signal's predictor (its [[signals]] table): family and rule, as the built-in conditions' (models.md §1.4)
USER_PREDICTORS = {"none": ("none", False), "TP": ("tp", False), "SP": ("sp", False), "SAP": ("sap", False),
                   "KB": ("kb", False), "SP-TD": ("sp", True), "SAP-TD": ("sap", True)}
USER_SEED_TAG = 1 << 16  # folded into a user condition's key before the CRC-32 of its name: apart from the built-ins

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
    test_trials_per_task: int = field(50, range=(1, None), doc="test trials per task, learning off [D]")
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
        if not self.learnable_tasks:
            raise ConfigError("world.learnable_tasks: name at least one task (the score is their mean test success)")
        if len(set(self.learnable_tasks)) != len(self.learnable_tasks):
            raise ConfigError(f"world.learnable_tasks: each task may appear once, got {list(self.learnable_tasks)}")
        gap = arm2d.reach_gap(np.asarray(self.object_centres, float)) - self.object_radius
        for k in self.learnable_tasks:
            if gap[k] > 0:
                raise ConfigError(f"world.learnable_tasks: task {k}'s object at {self.object_centres[k]} is out of the "
                                  f"arm's reach (no point of it within {gap[k]:.2f} of any hand position)")


@dataclass(frozen=True)
class ExpertConfig:
    gamma: float = field(0.9, range=(0.0, 1.0))
    lr_critic: float = field(0.08, range=(0.0, 1.0), doc="η_c (§3.2); as the predictor's η, at most 1")
    lr_actor: float = field(0.8, range=(0.0, 1.0), doc="η_a (§3.2); at most 1")
    noise: float = field(0.1, range=(0.0, 1.0), doc="half-width of the uniform command noise")
    actor_bias: str = field("fixed", choices=actor_critic.ACTOR_BIAS_MODES,
                            doc="§1.2: biases fixed at 0 (eq. 3.8); [D variant] learned with input 1, the earlier default")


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
class SignalConfig:
    """A user signal's settings ([[signals]]); a user condition without a table takes these defaults."""

    name: str = field("", doc="the signal as named in conditions: 'module:function' or 'path/to/file.py:function'")
    predictor: str = field("none", choices=tuple(USER_PREDICTORS),
                           doc="the predictor whose prediction, error and PE the signal sees (models.md §1.4)")
    tau: float = field(0.01, range=(1e-6, None), doc="[D] the selector's softmax temperature τ")
    alpha: float = field(0.35, range=(0.0, 1.0), doc="[D] the selector's EMA rate α")
    params: dict[str, float | tuple[float, ...]] = field(
        {}, doc="the function's parameters (default: its signature's); a list of values: one condition per value")


@dataclass(frozen=True)
class EngineConfig:
    checkpoint_every: int = field(20, range=(1, None), doc="segments between checkpoints")
    grouping: str = field("auto", choices=dispatch.GROUPINGS,
                          doc="[D] single: all replications in one vmapped group (fewest kernels per step, "
                              "for GPUs); width: two groups, the 2,500-wide predictors (SAP, KB) and the rest; "
                              "family: one group per predictor family (narrowest state, 2× faster on a CPU); "
                              "auto: family on a CPU; on a GPU width with the Pallas step kernel, else single")
    step_kernel: str = field("auto", choices=dispatch.STEP_KERNELS,
                             doc="[D] xla: the training loop as one lax.while_loop of vmapped steps (XLA); pallas: "
                                 "each group's training segment as one Pallas kernel, one program per replication "
                                 "(imjax/kernels/ch4_segment.py; off the GPU in interpret mode, for tests); auto: "
                                 "pallas on a GPU where the kernel supports the shapes (2.3x faster on an H100, "
                                 "docs/bench/history.md), xla elsewhere")
    steps_per_iteration: int = field(1, range=(1, 64),
                                     doc="[D] arm steps per while_loop iteration (unrolled): fewer loop "
                                         "iterations; the same trajectories up to float rounding (XLA fuses "
                                         "the unrolled body differently)")


@dataclass(frozen=True)
class Ch4Config:
    experiment: str = field("ch4", choices=("ch4",))
    seed: int = field(0, range=(0, 2**31 - 1))
    conditions: tuple[str, ...] = field(CONDITION_NAMES,
                                         doc="the 14 conditions; PEI-X:mode fixes PEI's mode; 'module:function' "
                                             "or 'file.py:function': a user signal (docs/add_a_signal.md)")
    replications: int = field(20, range=(1, None), doc="replications per condition and learning rate")
    replications_no_predictor: int = field(180, range=(1, None), doc="replications of TD and RND")
    protocol: ProtocolConfig = field(ProtocolConfig())
    world: WorldConfig = field(WorldConfig())
    expert: ExpertConfig = field(ExpertConfig())
    selector: SelectorConfig = field(SelectorConfig())
    predictor: PredictorConfig = field(PredictorConfig())
    engine: EngineConfig = field(EngineConfig())
    signals: tuple[SignalConfig, ...] = field((), doc="[[signals]]: settings of the user signals in conditions")

    def validate(self):
        if not self.conditions:
            raise ConfigError("conditions: name at least one condition")
        if len(set(self.conditions)) != len(self.conditions):
            raise ConfigError("conditions: each condition may appear once")
        for c in self.conditions:
            if c not in CONDITIONS and not user_signals.is_user_name(c):
                raise ConfigError(f"conditions: {c!r} is not allowed; choose from {list(ALL_CONDITION_NAMES)}, or name "
                                  "a user signal as 'module:function' or 'path/to/file.py:function'")
        named = [s.name for s in self.signals]
        for name in named:
            if name not in self.conditions or name in CONDITIONS:
                raise ConfigError(f"signals: {name!r} is not a user signal in conditions {list(self.conditions)}")
        if len(set(named)) != len(named):
            raise ConfigError("signals: each signal may have one [[signals]] table")
        try:  # (a point's name, signal[p=v], is no condition name: the two cannot clash)
            user_points(self)
        except user_signals.SignalError as e:
            raise ConfigError(str(e)) from None


class UserPoint(NamedTuple):
    """One condition of a user signal: the signal at one value of each of its parameters."""

    name: str  # the condition's name in the replication table: the signal's, [param=value, …] for swept ones
    signal: str  # the signal's name in conditions
    condition: Condition  # its family, SIGNAL_USER, its rule
    tau: float
    alpha: float
    values: tuple[tuple[str, float], ...]  # every parameter, in the signature's order


def _signal_config(cfg: Ch4Config, name: str) -> SignalConfig:
    return next((s for s in cfg.signals if s.name == name), SignalConfig(name=name))


def user_points(cfg: Ch4Config) -> dict[str, UserPoint]:
    """Every user condition's points in the config's order, each signal loaded and checked before any compute
    (user_signals.check: it traces, returns one finite float); SignalError otherwise."""
    points = {}
    for name in (c for c in cfg.conditions if c not in CONDITIONS):
        sc = _signal_config(cfg, name)
        signal = _load_signal(name)
        unknown = sorted(set(sc.params) - set(signal.param_names))
        if unknown:
            raise user_signals.SignalError(f"signal {name!r}: no parameter {unknown[0]!r} in its signature "
                                           f"(parameters: {list(signal.param_names) or 'none'})")
        axes = [[(p, float(v)) for v in (sc.params[p] if isinstance(sc.params.get(p), tuple) else
                                         (sc.params.get(p, default),))] for p, default in signal.defaults]
        for axis in axes:
            if not axis:
                raise user_signals.SignalError(f"signal {name!r}: an empty list of values for a parameter")
        family, td_rule = USER_PREDICTORS[sc.predictor]
        cond = Condition(name, family, SIGNAL_USER, td_rule)
        swept = [a[0][0] for a in axes if len(a) > 1]
        for values in itertools.product(*axes):
            point = user_signals.point_name(name, {p: v for p, v in values if p in swept})
            points[point] = UserPoint(point, name, cond._replace(name=point), sc.tau, sc.alpha, tuple(values))
        _check_signal(signal, tuple(tuple(p.values) for p in points.values() if p.signal == name),
                      2 * cfg.predictor.pei_window)
    return points


@cache
def _load_signal(name: str) -> user_signals.UserSignal:
    return user_signals.load(name)


@cache
def _check_signal(signal: user_signals.UserSignal, values: tuple, capacity: int) -> None:
    """user_signals.check once per signal, points and capacity (a config is validated at every override)."""
    user_signals.check(signal, [dict(v) for v in values], capacity)


def condition_of(cfg: Ch4Config, name: str) -> Condition:
    """A replication table's condition: a built-in one, or a user signal's point."""
    return CONDITIONS[name] if name in CONDITIONS else user_points(cfg)[name].condition


def user_signal_list(cfg: Ch4Config) -> tuple[user_signals.UserSignal, ...]:
    """The config's user signals in its order: SystemParams.user_signal indexes this."""
    return tuple(_load_signal(c) for c in cfg.conditions if c not in CONDITIONS)


class Replication(NamedTuple):
    """One row of the run's replication table."""

    condition: str
    lr_index: int  # -1 for conditions without a predictor
    lr: float  # nan without a predictor
    rep: int


def condition_names(cfg: Ch4Config) -> list[str]:
    """The conditions of the replication table: the config's, each user signal as its parameter points."""
    points = user_points(cfg)
    return [n for c in cfg.conditions for n in ([c] if c in CONDITIONS else
                                                [p for p, up in points.items() if up.signal == c])]


def replication_table(cfg: Ch4Config) -> list[Replication]:
    rows = []
    for c in condition_names(cfg):
        if condition_of(cfg, c).family == "none":
            rows += [Replication(c, -1, float("nan"), r) for r in range(cfg.replications_no_predictor)]
        else:
            rows += [Replication(c, i, lr, r) for i, lr in enumerate(cfg.predictor.lrs)
                     for r in range(cfg.replications)]
    return rows


def replication_key(seed: int, row: Replication) -> jax.Array:
    """Key of a replication from (seed, condition, sweep index, replication); a user condition by the CRC-32 of
    its name (beside USER_SEED_TAG)."""
    key = jax.random.key(seed)
    if row.condition in CONDITIONS:
        key = jax.random.fold_in(key, ALL_CONDITION_NAMES.index(row.condition))
    else:
        key = jax.random.fold_in(jax.random.fold_in(key, USER_SEED_TAG), zlib.crc32(row.condition.encode()))
    key = jax.random.fold_in(key, row.lr_index + 1)
    return jax.random.fold_in(key, row.rep)


def system_params(cfg: Ch4Config, row: Replication) -> SystemParams:
    cond = condition_of(cfg, row.condition)
    sel = cfg.selector
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    user = {}
    if cond.signal == SIGNAL_USER:
        point = user_points(cfg)[row.condition]
        tau, alpha = point.tau, point.alpha
        signals_ = user_signal_list(cfg)
        width = max(len(s.param_names) for s in signals_) or 1
        values = [v for _, v in point.values]
        user = {"user_signal": jnp.asarray([s.name for s in signals_].index(point.signal), jnp.int32),
                "user_params": f32(values + [0.0] * (width - len(values)))}
    else:
        tau = {SIGNAL_PE: sel.tau_pe, SIGNAL_PEI: sel.tau_pei, SIGNAL_TD: sel.tau_td, SIGNAL_RND: 1.0}[cond.signal]
        alpha = sel.alpha_td if cond.signal == SIGNAL_TD else sel.alpha
    return SystemParams(
        expert=actor_critic.params(cfg.expert.gamma, cfg.expert.lr_critic, cfg.expert.lr_actor, cfg.expert.actor_bias),
        noise=f32(cfg.expert.noise), signal=jnp.asarray(cond.signal, jnp.int32), tau=f32(tau), alpha=f32(alpha),
        pei_mode=jnp.asarray(signals.PEI_MODES.index(cond.pei_mode or cfg.predictor.pei_mode), jnp.int32),
        predictor=PredictorParams(kind=jnp.asarray(KINDS[cond.family], jnp.int32),
                                  lr=f32(0.0 if np.isnan(row.lr) else row.lr),
                                  td_rule=jnp.asarray(cond.td_rule), gamma=f32(cfg.predictor.gamma_td)), **user)


def layout_of(cfg: Ch4Config) -> arm2d.ObjectLayout:
    return arm2d.ObjectLayout(jnp.asarray(cfg.world.object_centres, jnp.float32),
                              jnp.asarray(cfg.world.object_radius, jnp.float32))


class GroupInputs(NamedTuple):
    """The inputs of one replication: its traced numbers and its object layout."""

    params: SystemParams
    layout: arm2d.ObjectLayout


@dataclass(frozen=True)
class ArmGroup:
    """A group's coupled system as the engine's GroupSystem (engine/segment.py): what a chapter-4
    segment records (§3.5: per task selections, successes, mean IM signal and prediction per block)
    and its test (test_trials trials per task)."""

    system: CoupledArmSystem

    def init(self, key, inputs: GroupInputs):
        return self.system.init(key, inputs.layout, inputs.params)

    def block_init(self):
        return block_init(self.system.spec.n_tasks)

    def train_step(self, state, inputs: GroupInputs, trials_per_segment):
        return self.system.train_step(state, inputs.layout, inputs.params, trials_per_segment)

    def segment_metrics(self, state) -> dict:
        b = state.block
        n_sel = jnp.maximum(b.selections, 1).astype(jnp.float32)
        return {"train_selections": b.selections, "train_successes": b.successes,
                "signal_mean": b.signal_sum / n_sel, "prediction_mean": b.prediction_sum / n_sel, "steps": b.steps}

    def test(self, state, key, inputs: GroupInputs, trials):
        return self.system.test_success(state.experts, key, inputs.layout, inputs.params, trials)


def task_spec(cfg: Ch4Config) -> ArmTaskSpec:
    """The coupled system's static shapes of a chapter-4 config (§3)."""
    return ArmTaskSpec(n_tasks=N_TASKS, max_steps=cfg.protocol.max_steps, pei_window=cfg.predictor.pei_window)


USER_GROUP_PREFIX = "user-"  # the groups of user signals' replications (group_of)


def group_system(spec: ArmTaskSpec, cfg: Ch4Config, conditions) -> CoupledArmSystem:
    """The coupled system a group of replications shares: the predictor families of its conditions, and the
    config's user signals where the group has any."""
    conds = [condition_of(cfg, c) for c in conditions]
    user = user_signal_list(cfg) if any(c.signal == SIGNAL_USER for c in conds) else ()
    return CoupledArmSystem(spec, tuple({c.family for c in conds}), user)


def group_systems(spec: ArmTaskSpec, cfg: Ch4Config, conditions: list[str],
                  groups: dict[str, list[int]]) -> dict[str, CoupledArmSystem]:
    """Group name -> the coupled system its replications share (conditions: each table row's condition)."""
    return {g: group_system(spec, cfg, [conditions[i] for i in idx]) for g, idx in groups.items()}


def group_of(cfg: Ch4Config, grouping: str, condition: str) -> str:
    """A replication's group: dispatch.group_name of its family; a user signal's in a user- group of its own."""
    cond = condition_of(cfg, condition)
    name = dispatch.group_name(grouping, cond.family)
    return USER_GROUP_PREFIX + name if cond.signal == SIGNAL_USER else name


def build_plan(cfg: Ch4Config, rows: list[Replication] | None = None) -> Plan:
    """The engine's plan of a chapter-4 run: groups, initial state, segment function, table.

    rows: the replications to run (default: the config's whole table).
    """
    spec = task_spec(cfg)
    rows = replication_table(cfg) if rows is None else rows
    layout = layout_of(cfg)
    step_kernel, grouping = dispatch.resolve_engine(cfg.engine.step_kernel, cfg.engine.grouping, spec,
                                                    jax.default_backend())
    p = cfg.protocol
    trainer_of = None
    xla_groups = sorted(user_groups(cfg, rows, grouping))
    if step_kernel == "pallas":
        trainer_of = lambda groups: dispatch.pallas_trainer(  # noqa: E731
            {g: s.system for g, s in groups.items()}, p.trials_per_segment,
            xla_groups={g: groups[g] for g in xla_groups}, steps_per_iteration=cfg.engine.steps_per_iteration)
    return grouped_plan(
        "ch4", [r._asdict() for r in rows],
        group_of=lambda row: group_of(cfg, grouping, row["condition"]),
        system_of=lambda _, group_rows: ArmGroup(group_system(spec, cfg, [r["condition"] for r in group_rows])),
        inputs_of=lambda row: GroupInputs(system_params(cfg, Replication(**row)), layout),
        key_of=lambda row: replication_key(cfg.seed, Replication(**row)),
        n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment,
        test_trials=p.test_trials_per_task, steps_per_iteration=cfg.engine.steps_per_iteration, trainer_of=trainer_of,
        engine={"step_kernel": step_kernel, "grouping": grouping,
                **({"kernel_layouts": ch4_segment.layouts_text(), "xla_groups": xla_groups}
                   if step_kernel == "pallas" else {})})


def user_groups(cfg: Ch4Config, rows: list[Replication], grouping: str) -> set[str]:
    """The groups of the rows' user-signal replications."""
    return {group_of(cfg, grouping, r.condition) for r in rows if condition_of(cfg, r.condition).signal == SIGNAL_USER}


def describe(cfg: Ch4Config, plan: Plan) -> str:
    """The line `imjax run` prints before the run, with the path each group takes where user signals are in it."""
    per = Counter(row["condition"] for row in plan.table)
    line = (f"[ch4] {plan.n_rows} replications ({', '.join(f'{c} {n}' for c, n in per.items())}; "
            f"{len(plan.groups)} program group(s)), {cfg.protocol.trials:,} trials each")
    user = sorted(g for g in plan.groups if g.startswith(USER_GROUP_PREFIX))
    if not user:
        return line
    builtin = [g for g in plan.groups if g not in user]
    kernel = plan.engine["step_kernel"] == "pallas"
    path = (f"; user signals on the XLA path in group(s) {', '.join(user)}"
            + (f", the built-in conditions in the {'Pallas kernel' if kernel else 'XLA loop'}" if builtin else ""))
    return line + path


def compact(cfg: Ch4Config, metrics: dict, table: list[dict]) -> dict:
    """What the chapter-4 report reads, packed without loss (engine/store.py): every replication's test
    success per task and training selections per task; the mean IM signal of the TD replications (the
    TD figure; 0 in the other rows)."""
    td = np.array([row["condition"] == "TD" for row in table])[:, None, None]
    return {**store.pack("test_success", metrics["test_success"], cfg.protocol.test_trials_per_task),
            **store.pack("train_selections", metrics["train_selections"]),
            **store.pack("signal_mean", np.where(td, metrics["signal_mean"], 0.0).astype(np.float32))}

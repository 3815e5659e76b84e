"""Chapter 3 (models.md §2): the dopamine model. An eye and a 2-DoF arm learn to foveate, touch, grasp and
eat food, driven by the reward of eating plus the temporary intrinsic reinforcements of event predictors.

A run holds set-ups × conditions × eating rewards Re × replications. Each set-up is one vmapped group
(set-up 2 has the distractor's inputs and predictor, so its program differs); the condition and Re are
traced, so the conditions and the Re sweep run inside each group's program.
Every ``trials_per_segment`` trials each replication is tested (§2.4: TEST_MEASURES of
systems/dopamine.py over ``test_trials`` trials, learning off, noise on).

``variants`` is §2.5's sensitivity map: each variant is the config's [D] choices with some changed
("hand_radius=0.25", "carry=snap+grasp_error=noise"; "default" changes none). Every choice is traced
(envs/eye_arm.Geometry, systems/dopamine.Codings), so all variants run in each group's one program. A
replication's key does not depend on its variant (common random numbers across variants), nor on the
position of its Re in the list: the default variant of a sweep repeats the rows of a run with the same
seed, set-up, condition, Re and replication index.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from imjax.config import ConfigError, field, override, require_whole_segments
from imjax.core import actor_critic
from imjax.engine import store
from imjax.engine.plan import Plan, grouped_plan
from imjax.envs import eye_arm
from imjax.kernels import ch3_segment, dispatch
from imjax.systems import dopamine as d

SETUPS = (1, 2)
DEFAULT_VARIANT = "default"
# the [D] choices a variant may change (§2.5): name -> the config section that holds it
VARIANT_FIELDS = {"hand_radius": "world", "fovea_radius": "world", "mouth": "world", "carry": "world",
                  "off_retina": "world", "grasp_error": "learning", "touch_flag": "learning",
                  "actor_bias": "learning", "predictor_bias": "learning", "predictor_displacement": "learning"}


def _value(text: str):
    """A variant's value as written: a number, numbers joined by ":" (the mouth), or a name."""
    try:
        numbers = tuple(float(v) for v in text.split(":"))
    except ValueError:
        return text
    return numbers if len(numbers) > 1 else numbers[0]


def parse_variant(text: str) -> dict:
    """A §2.5 variant: "default" (no change) or "name=value" pairs joined by "+", name one of
    VARIANT_FIELDS (mouth as "x0:x1:y0:y1") -> {name: value}. The values are checked by the config's own
    field rules where they are applied (variant_sections)."""
    if text == DEFAULT_VARIANT:
        return {}
    out = {}
    for part in text.split("+"):
        name, eq, value = part.partition("=")
        if not eq or name not in VARIANT_FIELDS:
            raise ConfigError(f"variants: {text!r}: {part!r} is not name=value with name one of "
                              f"{sorted(VARIANT_FIELDS)} (or the whole variant {DEFAULT_VARIANT!r})")
        if name in out:
            raise ConfigError(f"variants: {text!r} sets {name} twice")
        out[name] = _value(value)
    return out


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
    hand_radius: float = field(eye_arm.HAND_RADIUS, range=(0.0, 1.0),
                               doc="[D] touch at hand + food radius (§2.1, §2.5: 0.10 / 0 / 0.25)")
    fovea_radius: float = field(eye_arm.FOVEA_RADIUS, range=(0.0, 2.0),
                                doc="fovea overlap at fovea + food radius: 0, a point sensor (§2.1); §2.5: 0.05 / 0.25 / 0.5")
    mouth: tuple[float, float, float, float] = field(eye_arm.MOUTH, doc="[D] x0, x1, y0, y1 (§2.5: or y one unit lower)")
    carry: str = field(eye_arm.CARRY, choices=eye_arm.CARRY_MODES, doc="[D] held food keeps its offset, or snaps to the hand")
    off_retina: str = field(d.OFF_RETINA, choices=d.OFF_RETINA_MODES, doc="[D] the arm's input with the hand off the retina")

    def validate(self):
        m = self.mouth
        if not (m[0] < m[1] and m[2] < m[3]):
            raise ConfigError(f"world.mouth: x0, x1, y0, y1 with x0 < x1 and y0 < y1, got {m}")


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
    grasp_error: str = field(d.GRASP_ERROR, choices=d.GRASP_ERRORS, doc="[D] the grasp unit's o^n (§2.2)")
    touch_flag: str = field(d.TOUCH_FLAG, choices=d.TOUCH_FLAG_MODES, doc="[D] the touch flag's coding (§2.2)")
    actor_bias: str = field("fixed", choices=actor_critic.ACTOR_BIAS_MODES,
                            doc="§1.2: the actors' biases fixed at 0 (eq. 3.8); [D variant] learned, the earlier default")
    predictor_bias: str = field(d.PREDICTOR_BIAS, choices=d.PREDICTOR_BIAS_MODES,
                                doc="§2.3: no predictor bias (eq. 3.12); [D variant] learned with input 1 (earlier default)")
    predictor_displacement: str = field(d.PREDICTOR_DISPLACEMENT, choices=d.PREDICTOR_DISPLACEMENTS,
                                        doc="[D] §2.3, §2.5: the predictors' planned displacement: the executed "
                                            "(noisy, clipped) command, or the command before its noise")


@dataclass(frozen=True)
class Ch3Engine:
    checkpoint_every: int = field(20, range=(1, None), doc="segments between checkpoints")
    step_kernel: str = field("auto", choices=dispatch.STEP_KERNELS,
                             doc="[D] xla: the training loop as one lax.while_loop of vmapped steps (XLA); pallas: "
                                 "each set-up's training segment as one Pallas kernel, one program per replication "
                                 "(imjax/kernels/ch3_segment.py; off the GPU in interpret mode, for tests); auto: "
                                 "pallas on a GPU, xla elsewhere")


@dataclass(frozen=True)
class Ch3Config:
    experiment: str = field("ch3", choices=("ch3",))
    seed: int = field(0, range=(0, 2**31 - 1))
    setups: tuple[int, ...] = field(SETUPS, choices=SETUPS, doc="1: food only; 2: with the distractor")
    conditions: tuple[str, ...] = field(d.CONDITIONS, choices=d.CONDITIONS)
    reward_eat: tuple[float, ...] = field((15.0,), range=(0.0, None), doc="Re values, a traced sweep axis (§2.4)")
    variants: tuple[str, ...] = field((DEFAULT_VARIANT,), doc="§2.5 variants of the [D] choices, a traced axis "
                                      "('default', or name=value pairs joined by '+': parse_variant)")
    replications: int = field(10, range=(1, None), doc="replications per set-up, condition and Re (§2.4)")
    protocol: Ch3Protocol = field(Ch3Protocol())
    world: Ch3World = field(Ch3World())
    learning: Ch3Learning = field(Ch3Learning())
    engine: Ch3Engine = field(Ch3Engine())

    def validate(self):
        for name in ("setups", "conditions", "reward_eat", "variants"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ConfigError(f"{name}: each value may appear once")
        if not self.variants:
            raise ConfigError("variants: at least one (\"default\" for the config's own choices)")
        for v in self.variants:
            variant_sections(self, v)


def spec_of(cfg: Ch3Config, setup: int) -> d.DopamineSpec:
    world = eye_arm.EyeArmParams(distractor=setup == 2, max_steps=cfg.protocol.max_steps)
    return d.DopamineSpec(world=world)


def variant_sections(cfg: Ch3Config, variant: str) -> dict:
    """The config's sections that VARIANT_FIELDS names, with the variant's changes, each change checked by
    the section's own field rules (type, range, choices, validate); errors name the variant."""
    sections = {"world": cfg.world, "learning": cfg.learning}
    for name, value in parse_variant(variant).items():
        try:
            sections[VARIANT_FIELDS[name]] = override(sections[VARIANT_FIELDS[name]], name, value)
        except ConfigError as e:
            raise ConfigError(f"variants: {variant!r}: {e}") from None
    return sections


def choices_of(cfg: Ch3Config, variant: str = DEFAULT_VARIANT) -> dict:
    """The [D] choices of VARIANT_FIELDS for one variant: the config's, with the variant's changes."""
    sections = variant_sections(cfg, variant)
    return {name: getattr(sections[section], name) for name, section in VARIANT_FIELDS.items()}


def params_of(cfg: Ch3Config, condition: str, reward_eat: float, variant: str = DEFAULT_VARIANT) -> d.DopamineParams:
    lc, c = cfg.learning, choices_of(cfg, variant)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    geometry = eye_arm.geometry(c["hand_radius"], c["fovea_radius"], c["mouth"], c["carry"])
    codings = d.codings(c["touch_flag"], c["off_retina"], c["grasp_error"], c["predictor_bias"],
                        c["predictor_displacement"])
    return d.DopamineParams(jnp.asarray(d.CONDITIONS.index(condition), jnp.int32),
                            actor_critic.params(lc.gamma, lc.lr_critic, lc.lr_actor, c["actor_bias"]), f(lc.eye_noise),
                            f(lc.arm_noise), f(lc.predictor_gamma), f(lc.predictor_lr), f(reward_eat), f(lc.grasp_cost),
                            geometry, codings)


def group_name(setup: int) -> str:
    return f"setup{setup}"


def replication_key(cfg: Ch3Config, row: dict) -> jax.Array:
    k = jax.random.fold_in(jax.random.key(cfg.seed), SETUPS.index(row["setup"]))
    k = jax.random.fold_in(k, d.CONDITIONS.index(row["condition"]))
    return jax.random.fold_in(jax.random.fold_in(k, round(row["reward_eat"] * 1000)), row["rep"])


def replication_table(cfg: Ch3Config) -> list[dict]:
    return [{"setup": s, "condition": c, "reward_eat": re, "variant": v, "rep": r}
            for s in cfg.setups for c in cfg.conditions for v in cfg.variants for re in cfg.reward_eat
            for r in range(cfg.replications)]


def build_plan(cfg: Ch3Config, rows: list[dict] | None = None, test_trials: int | None = None) -> Plan:
    """The plan of the config's replication table (or of some of its rows, e.g. a bench's batch; a bench
    that times the training alone passes test_trials = 0)."""
    p = cfg.protocol
    rows = replication_table(cfg) if rows is None else rows
    test_trials = p.test_trials if test_trials is None else test_trials
    step_kernel = dispatch.resolve_step_kernel(cfg.engine.step_kernel, jax.default_backend())
    trainer_of = None
    if step_kernel == "pallas":
        trainer_of = lambda systems: dispatch.ch3_pallas_trainer(systems, p.trials_per_segment)  # noqa: E731
    return grouped_plan(
        "ch3", rows, group_of=lambda row: group_name(row["setup"]),
        system_of=lambda g, members: d.DopamineSystem(spec_of(cfg, members[0]["setup"]), p.trials_per_segment),
        inputs_of=lambda row: params_of(cfg, row["condition"], row["reward_eat"], row["variant"]),
        key_of=lambda row: replication_key(cfg, row),
        n_segments=p.trials // p.trials_per_segment, trials_per_segment=p.trials_per_segment, test_trials=test_trials,
        trainer_of=trainer_of, engine={"step_kernel": step_kernel,
                                       **({"kernel_layout": ch3_segment.LAYOUT.text()} if step_kernel == "pallas" else {})})


def describe(cfg: Ch3Config, plan: Plan) -> str:
    variants = f" × {len(cfg.variants)} variants" if len(cfg.variants) > 1 else ""
    return (f"[ch3] {plan.n_rows} replications (set-ups {list(cfg.setups)} × {len(cfg.conditions)} conditions × "
            f"Re {list(cfg.reward_eat)}{variants} × {cfg.replications}), {cfg.protocol.trials:,} trials each")


def compact(cfg: Ch3Config, metrics: dict, table: list[dict]) -> dict:
    """What the chapter-3 report reads, packed without loss (engine/store.py): the test counts, each
    training segment's trials eaten and steps, the event reinforcements per step."""
    parts = {}
    for name in ("test_success", "eaten_trials", "steps", "reward_events_per_step"):
        parts.update(store.pack(name, metrics[name]))
    return parts

"""Which engine a run uses: the step kernel (XLA loop or a Pallas segment kernel) and, in chapter 4, the
grouping of its replications, resolved from the config's "auto" on the backend at hand."""

from __future__ import annotations

from imjax.engine import segment
from imjax.engine.segment import GroupSystem
from imjax.kernels import ch3_segment, ch4_segment, ch5_step
from imjax.systems.coupled_arm import ArmTaskSpec, CoupledArmSystem
from imjax.systems.predictor_families import KINDS

STEP_KERNELS = ("auto", "xla", "pallas")
GROUPINGS = ("auto", "single", "width", "family")
WIDE_FAMILIES = ("sap", "kb")  # predictors over the 10×10×5×5 state-action grid


def resolve_step_kernel(step_kernel: str, backend: str, supported: bool = True) -> str:
    """The step kernel that "auto" stands for: the Pallas kernel on a GPU where it supports the shapes, the XLA
    loop elsewhere (a CPU runs a kernel only in interpret mode, for tests)."""
    if step_kernel == "auto":
        return "pallas" if backend == "gpu" and supported else "xla"
    return step_kernel


def resolve_engine(step_kernel: str, grouping: str, spec: ArmTaskSpec, backend: str) -> tuple[str, str]:
    """(step kernel, grouping) that "auto" stands for on this backend: on a GPU the Pallas kernel
    where it supports the shapes, with width groups; on a CPU the XLA loop, one group per family."""
    step_kernel = resolve_step_kernel(step_kernel, backend,
                                      not ch4_segment.unsupported(CoupledArmSystem(spec, tuple(KINDS))))
    if grouping == "auto":
        grouping = "family" if backend == "cpu" else ("width" if step_kernel == "pallas" else "single")
    return step_kernel, grouping


def group_name(grouping: str, family: str) -> str:
    """The group of a replication whose predictor family is `family`: "all" (single), "wide" / "narrow"
    (width: SAP and KB apart from the rest) or the family itself (family)."""
    if grouping == "single":
        return "all"
    if grouping == "width":
        return "wide" if family in WIDE_FAMILIES else "narrow"
    return family


def pallas_trainer(systems: dict[str, CoupledArmSystem], trials_per_segment: int,
                   xla_groups: dict[str, GroupSystem] | None = None, steps_per_iteration: int = 1):
    """The engine's trainer (engine.segment.Trainer) that runs each group's training in one kernel, except the
    groups of xla_groups (group -> its GroupSystem: those with user signals, which the kernel does not run),
    trained as the XLA loop does, in one while_loop of their own in the same segment."""
    xla_groups = xla_groups or {}
    for g, system in systems.items():
        if g not in xla_groups:
            ch4_segment.check_supported(system)

    def train(states, inputs):
        out = {g: ch4_segment.train_segment(systems[g], st, inputs[g], trials_per_segment)
               for g, st in states.items() if g not in xla_groups}
        if xla_groups:
            out.update(segment.train_groups(xla_groups, {g: states[g] for g in xla_groups}, inputs, trials_per_segment,
                                            steps_per_iteration))
        return {g: out[g] for g in states}

    return train


def ch3_pallas_trainer(systems: dict, trials_per_segment: int, layout: ch3_segment.KernelLayout | None = None):
    """The engine's trainer that runs every chapter-3 group's training in one kernel launch
    (kernels/ch3_segment.py); the groups' specs are checked here, before any compute."""
    ch3_segment.shared_spec(systems.values())

    def train(states, inputs):
        return ch3_segment.train_groups(systems, states, inputs, trials_per_segment, layout=layout)

    return train


def ch5_pallas_trainer(groups: dict, steps_per_iteration: int = 1):
    """The engine's trainer that runs every chapter-5 group's control steps as one Pallas kernel a step beside
    MJX's kinematics, all groups in one while_loop (kernels/ch5_step.py); groups: name -> a GroupSystem holding
    its GoalExpertSystem as `.system`, checked here, before any compute."""
    systems = {g: s.system for g, s in groups.items()}
    ch5_step.check_supported(systems)
    randoms = ch5_step.RANDOMS  # read when the trainer is built, as the module's other settings are

    def train(states, inputs):
        return ch5_step.train_groups(systems, states, inputs, steps_per_iteration=steps_per_iteration, randoms=randoms)

    return train

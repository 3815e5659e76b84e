"""Which engine a chapter-4 run uses: the step kernel (XLA loop or the Pallas segment kernel) and the
grouping of its replications, resolved from the config's "auto" on the backend at hand."""

from __future__ import annotations

from imjax.kernels import ch4_segment
from imjax.systems.coupled_arm import ArmTaskSpec, CoupledArmSystem
from imjax.systems.predictor_families import KINDS

STEP_KERNELS = ("auto", "xla", "pallas")
GROUPINGS = ("auto", "single", "width", "family")
WIDE_FAMILIES = ("sap", "kb")  # predictors over the 10×10×5×5 state-action grid


def resolve_engine(step_kernel: str, grouping: str, spec: ArmTaskSpec, backend: str) -> tuple[str, str]:
    """(step kernel, grouping) that "auto" stands for on this backend: on a GPU the Pallas kernel
    where it supports the shapes, with width groups; on a CPU the XLA loop, one group per family."""
    if step_kernel == "auto":
        supported = not ch4_segment.unsupported(CoupledArmSystem(spec, tuple(KINDS)))
        step_kernel = "pallas" if backend == "gpu" and supported else "xla"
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


def pallas_trainer(systems: dict[str, CoupledArmSystem], trials_per_segment: int):
    """The engine's trainer (engine.segment.Trainer) that runs each group's training in one kernel."""
    for system in systems.values():
        ch4_segment.check_supported(system)

    def train(states, inputs):
        return {g: ch4_segment.train_segment(systems[g], st, inputs[g], trials_per_segment) for g, st in states.items()}

    return train

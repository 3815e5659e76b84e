"""Registers, spills and resident programs per SM of the chapter-4 segment kernel for an H100 (sm_90), on a machine
without a GPU: the kernel of each width group is lowered with Pallas' Triton backend (its Triton module captured as
text), then compiled for sm_90 by a separately installed Triton (pip `triton`, which bundles ptxas) and read back with
its cuobjdump. The GPU's own compile (XLA's bundled Triton) may allocate a little differently; this is a guide for
which layouts to time, not a measurement of speed.

Usage: python scripts/profiling/kernel_registers.py --triton-python PY [VARIANT ...]
  PY: a Python with `triton` installed (e.g. a venv: pip install triton);
  VARIANT = GROUP=WARPS,CHUNK,MEMORY[,REPS[,HISTORY]] (GROUP narrow|wide; the layout text of
  ch4_segment.KernelLayout.parse, as scripts/profiling/bench_kernel_variants.py takes it; REPS must be 1);
  default: the current layouts and their neighbours.
Internal: python scripts/profiling/kernel_registers.py --compile WARPS FILE.ttir (run by PY)."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

REGISTERS_PER_SM, MAX_WARPS_PER_SM, MAX_PROGRAMS_PER_SM, SMS = 65536, 64, 32, 132  # H100 SXM


def resident_programs_per_sm(registers: int, warps: int) -> int:
    """Programs an SM holds at once, limited by registers (allocated per warp, in units of 256) and warps."""
    per_warp = -(-registers * 32 // 256) * 256
    return min(REGISTERS_PER_SM // per_warp // warps, MAX_WARPS_PER_SM // warps, MAX_PROGRAMS_PER_SM)


def compile_ttir(warps: int, path: str) -> dict:
    """(run with Triton) sm_90 cubin of a captured module -> its resource usage."""
    import triton
    from triton.backends.compiler import GPUTarget

    kernel = triton.compile(path, target=GPUTarget("cuda", 90, 32), options={"num_warps": warps, "num_stages": 3})
    cubin = Path(path).with_suffix(f".w{warps}.cubin")
    cubin.write_bytes(kernel.asm["cubin"])
    tool = Path(triton.__path__[0]) / "backends" / "nvidia" / "bin" / "cuobjdump"
    usage = subprocess.run([str(tool), "--dump-resource-usage", str(cubin)], capture_output=True, text=True).stdout
    fields = dict(tok.split(":", 1) for line in usage.splitlines() if "REG:" in line for tok in line.split())
    return {"registers": int(fields["REG"]), "stack_bytes": int(fields["STACK"]), "shared_bytes": int(fields["SHARED"])}


def capture(group: str, layout, out: Path) -> Path:
    """Lower the group's segment kernel with this KernelLayout (one replication of each of its conditions) and keep
    its Triton module."""
    import jax
    import jax._src.pallas.triton.pallas_call_registration as registration

    from imjax.experiments import ch4
    from imjax.kernels import ch4_segment

    ch4_segment.LAYOUT[group] = layout
    modules = []
    lower = registration.lowering.lower_jaxpr_to_triton_module

    def keep(*args, **kwargs):
        result = lower(*args, **kwargs)
        modules.append(result.module.operation.get_asm(enable_debug_info=False))
        return result

    registration.lowering.lower_jaxpr_to_triton_module = keep
    try:
        cfg = ch4.Ch4Config(protocol=ch4.ProtocolConfig(trials=1000, trials_per_segment=500, test_trials_per_task=0),
                            engine=ch4.EngineConfig(grouping="width", step_kernel="pallas"))
        rows = list({r.condition: r for r in ch4.replication_table(cfg)}.values())
        plan = ch4.build_plan(cfg, rows)
        state = plan.init_fn(*plan.init_args)
        system = ch4.group_systems(ch4.task_spec(cfg), cfg, [r.condition for r in rows], plan.groups)[group]

        def segment(s, inp):
            return ch4_segment.train_segment(system, s, inp, 500, interpret=False)

        jax.jit(segment).trace(state[group], plan.inputs[group]).lower(lowering_platforms=("cuda",))
    finally:
        registration.lowering.lower_jaxpr_to_triton_module = lower
    path = out / f"{group}_{layout.text().replace(',', '_')}.ttir"
    path.write_text(modules[-1])
    return path


def main(argv):
    if argv[:1] == ["--compile"]:
        print(json.dumps(compile_ttir(int(argv[1]), argv[2])))
        return
    if argv[:1] != ["--triton-python"] or len(argv) < 2:
        sys.exit(__doc__)
    from imjax.kernels import ch4_segment

    python = argv[1]
    variants = argv[2:] or [f"{g}={layout.text()}" for g, layout in ch4_segment.LAYOUT.items()] + [
        "narrow=1,4096,1,1,0", "narrow=2,4096,1,1,1", "wide=1,256,1,1,0", "wide=1,128,1,1,1", "wide=1,64,1,1,1"]
    parsed = [ch4_segment.parse_layouts(v) for v in variants]  # bad input fails here, before any compile
    out = Path(tempfile.mkdtemp(prefix="kernel_registers_"))
    captured = {}
    print(f"{'variant':>22} | registers | stack B | programs/SM | resident on {SMS} SMs")
    for v, layouts in zip(variants, parsed):
        (group, layout), = layouts.items()
        warps = layout.num_warps
        key = (group, layout._replace(num_warps=1))  # warps do not change the Triton module (a compile option)
        if key not in captured:
            captured[key] = capture(group, layout, out)
        r = subprocess.run([python, __file__, "--compile", str(warps), str(captured[key])], capture_output=True,
                           text=True)
        if r.returncode != 0:
            print(f"{v:>22} | compile failed: {r.stderr.strip().splitlines()[-1:]}")
            continue
        usage = json.loads(r.stdout.strip().splitlines()[-1])
        per_sm = resident_programs_per_sm(usage["registers"], warps)
        print(f"{v:>22} | {usage['registers']:9d} | {usage['stack_bytes']:7d} | {per_sm:11d} | {per_sm * SMS}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

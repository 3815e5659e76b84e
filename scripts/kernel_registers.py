"""Registers, spills and resident programs per SM of the chapter-4 segment kernel for an H100 (sm_90), on a machine
without a GPU: the kernel of each width group is lowered with Pallas' Triton backend (its Triton module captured as
text), then compiled for sm_90 by a separately installed Triton (pip `triton`, which bundles ptxas) and read back with
its cuobjdump. The GPU's own compile (XLA's bundled Triton) may allocate a little differently; this is a guide for
which layouts to time, not a measurement of speed.

Usage: python scripts/kernel_registers.py --triton-python PY [VARIANT ...]
  PY: a Python with `triton` installed (e.g. a venv: pip install triton);
  VARIANT = GROUP,WARPS,CHUNK,MEMORY[,HISTORY] (GROUP narrow|wide; CHUNK, MEMORY 0|1, HISTORY 0|1: KernelLayout's
  row_chunk, experts_in_memory, history_in_memory);
  default: the current layout and its options.
Internal: python scripts/kernel_registers.py --compile WARPS FILE.ttir (run by PY)."""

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


def capture(group: str, chunk: int, memory: bool, history: bool, out: Path) -> Path:
    """Lower the group's segment kernel (one replication of each of its conditions) and keep its Triton module."""
    import jax
    import jax._src.pallas.triton.pallas_call_registration as registration

    from imjax.experiments import ch4
    from imjax.kernels import ch4_segment

    # warps do not change the Triton module (they are a compile option: compile_ttir)
    ch4_segment.LAYOUT[group] = ch4_segment.KernelLayout(ch4_segment.LAYOUT[group].num_warps, chunk, memory,
                                                         history_in_memory=history)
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
        system = ch4.group_systems(ch4.task_spec(cfg), [r.condition for r in rows], plan.groups)[group]

        def segment(s, inp):
            return ch4_segment.train_segment(system, s, inp, 500, interpret=False)

        jax.jit(segment).trace(state[group], plan.inputs[group]).lower(lowering_platforms=("cuda",))
    finally:
        registration.lowering.lower_jaxpr_to_triton_module = lower
    path = out / f"{group}_c{chunk}_m{int(memory)}_h{int(history)}.ttir"
    path.write_text(modules[-1])
    return path


def main(argv):
    if argv[:1] == ["--compile"]:
        print(json.dumps(compile_ttir(int(argv[1]), argv[2])))
        return
    if argv[:1] != ["--triton-python"] or len(argv) < 2:
        sys.exit(__doc__)
    python, variants = argv[1], argv[2:] or ["narrow,4,4096,0", "narrow,2,4096,0", "narrow,4,4096,1", "narrow,2,4096,1",
                                             "wide,8,4096,0", "wide,4,4096,0", "wide,4,512,0", "wide,4,512,1"]
    out = Path(tempfile.mkdtemp(prefix="kernel_registers_"))
    captured = {}
    print(f"{'variant':>18} | registers | stack B | programs/SM | resident on {SMS} SMs")
    for v in variants:
        group, warps, chunk, memory, *history = v.split(",")
        key = (group, int(chunk), bool(int(memory)), bool(int(history[0])) if history else False)
        if key not in captured:
            captured[key] = capture(*key, out)
        r = subprocess.run([python, __file__, "--compile", warps, str(captured[key])], capture_output=True, text=True)
        if r.returncode != 0:
            print(f"{v:>18} | compile failed: {r.stderr.strip().splitlines()[-1:]}")
            continue
        usage = json.loads(r.stdout.strip().splitlines()[-1])
        per_sm = resident_programs_per_sm(usage["registers"], int(warps))
        print(f"{v:>18} | {usage['registers']:9d} | {usage['stack_bytes']:7d} | {per_sm:11d} | {per_sm * SMS}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

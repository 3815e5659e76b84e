"""Count the kernels of the training loop's body in an XLA dump (a proxy for launches per step).

Usage: XLA_FLAGS="--xla_dump_to=DIR --xla_dump_hlo_as_text" imjax bench ch4 --batches 64 --trials 2 ...
       python scripts/profiling/hlo_kernels.py DIR [--list]
The loop body is the computation with the most fusions in the optimized jit_segment module.
"""

import re
import sys
from collections import Counter
from pathlib import Path


def computations(text: str) -> dict[str, list[str]]:
    comps, cur = {}, None
    for line in text.split("\n"):
        m = re.match(r"^(ENTRY )?%?([\w.\-]+) .*\{$", line)
        if m:
            cur = m.group(2)
            comps[cur] = []
        elif cur and line.strip() == "}":
            cur = None
        elif cur:
            comps[cur].append(line)
    return comps


def main(argv: list[str]) -> None:
    files = sorted(Path(argv[0]).glob("*jit_segment*after_optimizations.txt"))
    if not files:
        sys.exit(f"no *jit_segment*after_optimizations.txt under {argv[0]}")
    comps = computations(files[-1].read_text())
    body = max(comps, key=lambda c: sum(" fusion(" in line for line in comps[c]))
    ops = Counter(m.group(1) for line in comps[body] for m in [re.search(r"= \S+ ([\w\-]+)\(", line)] if m)
    launched = {k: v for k, v in ops.items() if k not in ("get-tuple-element", "constant", "bitcast", "tuple", "parameter")}
    print(f"{files[-1].name}: loop body {body}: {sum(launched.values())} launched ops {dict(launched)}")
    if "--list" in argv:
        for line in comps[body]:
            m = re.search(r"= (\S+) (fusion|dot|custom-call|scatter|gather|copy)\(", line)
            if m:
                name = re.search(r'op_name="([^"]+)"', line)
                print(f"  {m.group(2):12s} {m.group(1)[:60]:60s} {(name.group(1).split('/')[-1] if name else '')[:60]}")


if __name__ == "__main__":
    main(sys.argv[1:])

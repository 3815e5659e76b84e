"""Summarise an Nsight Compute CSV (`ncu --csv --metrics gpu__time_duration.sum,dram__bytes_read.sum,
dram__bytes_write.sum`) by kernel name: launches, mean time and DRAM bytes per launch, share of the
total. Kernels launched fewer than --min-launches times (compile-time, set-up) are left out, so what
remains is the training loop's body.

Usage: python scripts/profiling/ncu_summary.py NCU.csv [--min-launches 30]
"""

import csv
import sys
from collections import defaultdict


def main(argv: list[str]) -> None:
    path = argv[0]
    min_launches = int(argv[argv.index("--min-launches") + 1]) if "--min-launches" in argv else 30
    with open(path) as f:
        lines = [line for line in f if line.startswith('"')]
    per_launch = defaultdict(dict)
    for row in csv.DictReader(lines):
        value = float(row["Metric Value"].replace(",", "") or 0)
        unit = row["Metric Unit"]
        scale = {"nsecond": 1e-3, "usecond": 1.0, "msecond": 1e3, "byte": 1.0, "Kbyte": 1e3, "Mbyte": 1e6,
                 "Gbyte": 1e9}.get(unit, 1.0)
        per_launch[(row["ID"], row["Kernel Name"], row["Grid Size"], row["Block Size"])][row["Metric Name"]] = value * scale
    by_name = defaultdict(lambda: [0, 0.0, 0.0, 0.0, "", ""])
    for (_, name, grid, block), m in per_launch.items():
        s = by_name[name]
        s[0] += 1
        s[1] += m.get("gpu__time_duration.sum", 0.0)
        s[2] += m.get("dram__bytes_read.sum", 0.0)
        s[3] += m.get("dram__bytes_write.sum", 0.0)
        s[4], s[5] = grid, block
    body = {k: v for k, v in by_name.items() if v[0] >= min_launches}
    total = sum(v[1] for v in body.values())
    launches = max((v[0] for v in body.values()), default=1)
    print(f"{len(body)} kernels launched >= {min_launches} times; body time {total / launches:.1f} us per "
          f"iteration (sum of kernel durations / {launches} launches of the most launched kernel)")
    print(f"{'us/launch':>9} {'share':>6} {'MB read':>8} {'MB write':>8} {'GB/s':>7} {'launches':>8}  grid  block  kernel")
    for name, (n, t, rd, wr, grid, block) in sorted(body.items(), key=lambda kv: -kv[1][1]):
        gbps = (rd + wr) / max(t, 1e-9) / 1e3
        print(f"{t / n:9.2f} {t / total:6.1%} {rd / n / 1e6:8.2f} {wr / n / 1e6:8.2f} {gbps:7.0f} {n:8d}  "
              f"{grid} {block}  {name[:90]}")


if __name__ == "__main__":
    main(sys.argv[1:])

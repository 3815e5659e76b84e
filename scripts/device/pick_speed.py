"""The speed settings a GPU run of chapter 6 takes from a bench made in the same call
(scripts/device/ch6_exp1_companion_gpu.sh): the fastest Pallas-kernel row with MJX's kinematics whose arrays equal
the earlier XLA step's, among `imjax bench ch6` files each timed under its own XLA_FLAGS. The closed form is an
option, not the default, and the number of warps is not a run setting, so neither is picked.

Usage: python3 scripts/device/pick_speed.py FILE[=XLA_FLAGS] ... prints "STEPS_PER_ITERATION XLA_FLAGS" ("-" for
XLA's defaults); "1 -" (the kernel's defaults) where no file or row qualifies. The choice goes to standard error.
"""

import json
import sys
from pathlib import Path


def pick(files: list[tuple[Path, str]]) -> tuple[int, str, float]:
    """(steps per iteration, XLA_FLAGS, µs per step) of the fastest qualifying row; (1, "", inf) if none."""
    best = (float("inf"), 1, "")
    for path, flags in files:
        if not path.exists():
            continue
        for r in json.loads(path.read_text())["training"]:
            if r["kinematics"] == "mjx" and r.get("same_arrays_as_earlier_xla_step") and "Pallas" in r["setting"]:
                spi = 4 if "4 steps" in r["setting"] else 1
                best = min(best, (r["sequential_step_seconds"] * 1e6, spi, flags))
    return best[1], best[2], best[0]


def main(argv: list[str]) -> None:
    files = [(Path(a.split("=", 1)[0]), a.split("=", 1)[1] if "=" in a else "") for a in argv]
    spi, flags, us = pick(files)
    print(spi, flags or "-")
    print(f"picked: {spi} steps per iteration, XLA_FLAGS {flags or 'defaults'} ({us:.1f} us)", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])

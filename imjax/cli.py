"""Command line: imjax run CONFIG | sweep SWEEP | report RUN_DIR | bench ch4 | bench ch5."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from imjax.config import ConfigError


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default: results/<experiment>/<config name>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--max-segments", type=int, default=None,
                   help="stop after this many segments in this call (resume later with --resume)")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop (with a checkpoint) after the first segment that ends past this many seconds")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.add_argument("--no-report", action="store_true", help="skip the report at the end")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="imjax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="run one experiment config (TOML)")
    p_run.add_argument("config", type=Path)
    _add_run_options(p_run)
    p_sweep = sub.add_parser("sweep", help="run a sweep file: a base config plus axes")
    p_sweep.add_argument("sweep", type=Path)
    _add_run_options(p_sweep)
    p_rep = sub.add_parser("report", help="(re)write scores, statistics, figures and report.md of a run")
    p_rep.add_argument("run_dir", type=Path)
    p_merge = sub.add_parser("merge", help="one chapter-4 run directory from runs that differ only in conditions "
                                           "(then: imjax report OUT)")
    p_merge.add_argument("run_dirs", type=Path, nargs="+")
    p_merge.add_argument("--out", type=Path, required=True, help="the merged run directory")
    p_merge.add_argument("--overwrite", action="store_true", help="replace an existing directory")
    p_bench = sub.add_parser("bench", help="measure speed (not a test)")
    p_bench.add_argument("which", choices=["ch4", "ch5", "scaling"],
                         help="ch4 / ch5: training-loop speed; scaling: the ch4 sweep on 1 device vs all local devices")
    p_bench.add_argument("--batches", type=str, default="1,64,512,2520", help="comma-separated batch sizes")
    p_bench.add_argument("--trials", type=int, default=100,
                         help="trials per measured segment (scaling: trials of the sweep slice, whole segments)")
    p_bench.add_argument("--numpy-steps", type=int, default=20000, help="steps of the NumPy reference loop")
    p_bench.add_argument("--grouping", choices=["auto", "single", "width", "family"], default="auto",
                         help="one vmapped group, SAP/KB apart (width), one group per predictor family, or auto "
                              "(family on a CPU; width with the Pallas kernel, else single, on a GPU)")
    p_bench.add_argument("--step-kernel", choices=["auto", "xla", "pallas"], default="auto",
                         help="ch4: the training loop in XLA or as one Pallas kernel per group (auto: pallas on a GPU)")
    p_bench.add_argument("--steps-per-iteration", type=int, default=1, help="arm steps per while_loop iteration")
    p_bench.add_argument("--world-steps", type=int, default=2000, help="ch5: control steps of the world-only loops")
    p_bench.add_argument("--max-steps", type=int, default=800, help="ch5: time-out of the timed training trials")
    p_bench.add_argument("--dynamic-batches", default=None,
                         help="ch5: batch sizes of the dynamic-backend world (default: --batches; on a 2-core CPU the "
                              "dynamic world at 2,048 takes over 10 minutes)")
    p_bench.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            from imjax.experiments.runs import run_config

            run_config(args.config, args)
        elif args.command == "sweep":
            from imjax.experiments.runs import run_sweep

            run_sweep(args.sweep, args)
        elif args.command == "report":
            from imjax.experiments.runs import report

            print(report(args.run_dir))
        elif args.command == "merge":
            from imjax.experiments.runs import merge_runs

            print(f"merged into {merge_runs(args.run_dirs, args.out, args.overwrite)}")
        elif args.command == "bench":
            if args.which == "ch5":
                from imjax.bench.ch5 import main as bench_main
            elif args.which == "scaling":
                from imjax.bench.scaling import main as bench_main
            else:
                from imjax.bench.ch4 import main as bench_main
            bench_main(args)
    except (ConfigError, FileNotFoundError) as e:
        print(f"imjax: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        if type(e).__name__ == "RunDirectoryError":
            print(f"imjax: error: {e}", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())

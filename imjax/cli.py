"""Command line: imjax list | run CONFIG | sweep SWEEP | report RUN_DIR | merge RUN_DIR… --out DIR | bench NAME.

Experiments and benches come from their registries (imjax/experiments/registry.py, imjax/bench);
nothing here knows a chapter. `imjax COMMAND --help` tells each command's options.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from imjax.config import ConfigError


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def _non_negative_seconds(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more seconds, got {text}")
    return value


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default: results/<experiment>/<config name>)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--max-segments", type=_positive_int, default=None,
                   help="stop after this many segments in this call, with a checkpoint (resume later with --resume; "
                        "default: every segment)")
    p.add_argument("--max-seconds", type=_non_negative_seconds, default=None,
                   help="stop (with a checkpoint) before a segment that would end past this many seconds after the "
                        "command began (start-up and compilation count), judged by the longest segment so far and "
                        "leaving the final writes' time (the report's is not counted: --no-report; default: no limit)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.add_argument("--no-report", action="store_true", help="skip the report at the end")
    d = p.add_argument_group("many processes (jax.distributed; README.md, \"Many hosts\")")
    d.add_argument("--distributed", action="store_true",
                   help="one run over several processes: each gets its share of the replications, process 0 writes "
                        "the run directory; the three options below default to what JAX detects (e.g. SLURM's variables)")
    d.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address and a free port")
    d.add_argument("--num-processes", type=_positive_int, default=None, help="how many processes take part")
    d.add_argument("--process-id", type=int, default=None, help="this process's index, 0 … num-processes − 1")


def _parser() -> argparse.ArgumentParser:
    from imjax.bench import BENCHES
    from imjax.experiments.registry import listing

    parser = argparse.ArgumentParser(prog="imjax", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="benches (imjax bench NAME): " + ", ".join(BENCHES))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", help="one of:")
    sub.add_parser("list", help="the experiments, their configs and the benches")
    p_run = sub.add_parser("run", help="run one experiment config (TOML)",
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog="experiments (a config's `experiment` key):\n" + listing())
    p_run.add_argument("config", type=Path, help="a config file, e.g. configs/ch4_smoke.toml")
    _add_run_options(p_run)
    p_sweep = sub.add_parser("sweep", help="run a sweep file: a base config plus axes")
    p_sweep.add_argument("sweep", type=Path, help="a sweep file (base = a config, [axes] = dotted overrides)")
    _add_run_options(p_sweep)
    p_rep = sub.add_parser("report", help="(re)write scores, statistics, figures and report.md of a run")
    p_rep.add_argument("run_dir", type=Path, help="a run directory (metrics.npz or metrics_compact.npz, config.toml, ...); "
                                                  "with --index, a results folder")
    p_rep.add_argument("--index", action="store_true",
                       help="write RUN_DIR/README.md instead: one row per run directory below it (chapter, what it "
                            "tests, layout, device, wall time, verdicts, a link to its report)")
    p_merge = sub.add_parser("merge", help="one run directory from runs that differ only in conditions (chapter 4) "
                                           "or systems (chapter 6) (then: imjax report OUT)")
    p_merge.add_argument("run_dirs", type=Path, nargs="+", help="two or more run directories of one experiment")
    p_merge.add_argument("--out", type=Path, required=True, help="the merged run directory")
    p_merge.add_argument("--overwrite", action="store_true", help="replace an existing directory")
    p_merge.add_argument("--replace", action="store_true",
                         help="a later run's conditions/systems replace the same ones of the earlier runs")
    p_bench = sub.add_parser("bench", help="measure speed (not a test); `imjax bench NAME --help` for its options",
                             formatter_class=argparse.RawDescriptionHelpFormatter,
                             epilog="benches:\n" + "\n".join(f"  {n:<8} {h}" for n, (_, h) in BENCHES.items()))
    p_bench.add_argument("which", choices=list(BENCHES), metavar="NAME",
                         help="which bench (below); its options follow it: `imjax bench NAME --help`")
    p_bench.add_argument("options", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return parser


def _bench(which: str, options: list[str]) -> None:
    from imjax.bench import BENCHES

    module_name, summary = BENCHES[which]
    module = importlib.import_module(module_name)
    p = argparse.ArgumentParser(prog=f"imjax bench {which}", description=summary)
    module.add_arguments(p)
    module.main(p.parse_args(options))


CALL_START = time.perf_counter()  # this command's start (before JAX is imported): what --max-seconds counts from


def main(argv: list[str] | None = None) -> int:
    call_start = CALL_START if argv is None else time.perf_counter()
    args = _parser().parse_args(argv)
    args.call_start = call_start
    if getattr(args, "distributed", False):  # before anything imports a module that touches a device
        from imjax.engine.distributed import initialize

        initialize(args.coordinator, args.num_processes, args.process_id)
    try:
        if args.command == "list":
            from imjax.bench import BENCHES
            from imjax.experiments.registry import listing

            print("experiments:\n" + listing() + "\n\nbenches (imjax bench NAME):\n"
                  + "\n".join(f"{n:<8} {h}" for n, (_, h) in BENCHES.items()))
        elif args.command == "run":
            from imjax.experiments.runs import run_config

            run_config(args.config, args)
        elif args.command == "sweep":
            from imjax.experiments.runs import run_sweep

            run_sweep(args.sweep, args)
        elif args.command == "report" and args.index:
            from imjax.analysis.index import write_index

            print(f"wrote {write_index(args.run_dir).resolve()}")
        elif args.command == "report":
            from imjax.experiments.runs import report

            print(report(args.run_dir))
        elif args.command == "merge":
            from imjax.experiments.runs import merge_runs

            print(f"merged into {merge_runs(args.run_dirs, args.out, args.overwrite, args.replace)}")
        elif args.command == "bench":
            _bench(args.which, args.options)
    except ConfigError as e:
        print(f"imjax: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a missing file, a read-only or full file system
        print(f"imjax: error: {e.filename + ': ' if e.filename and str(e.filename) not in str(e) else ''}{e}",
              file=sys.stderr)
        return 2
    except RuntimeError as e:
        if type(e).__name__ in ("RunDirectoryError", "DivergenceError", "RunDirectoryBusy", "RunDirectoryUnwritable"):
            print(f"imjax: error: {e}", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())

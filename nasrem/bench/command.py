"""``nasrem bench``'s command-line options and the command itself (:mod:`nasrem.cli` adds the sub-command)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nasrem.bench.goals import DEFAULT_CONFIG, BenchPlan
from nasrem.bench.report import format_report
from nasrem.bench.runner import run_bench
from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.run.summary import check_output_folder


# -- command line ----------------------------------------------------------------------------------
def add_bench_arguments(p: argparse.ArgumentParser) -> None:
    """The ``nasrem bench`` options (:mod:`nasrem.cli` adds the sub-command, run by :func:`cmd_bench`)."""
    p.add_argument(
        "config", nargs="?", default=DEFAULT_CONFIG, help=f"the run configuration (default {DEFAULT_CONFIG})"
    )
    p.add_argument("--quick", action="store_true", help="short measurements, under a minute in all")
    p.add_argument("--repeats", type=int, default=3, metavar="N", help="repeats of the noisy measurements (full run)")
    p.add_argument("--summary", metavar="PATH", help="write the report as JSON here")
    p.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="CONFIG",
        help="measure the kinematics support for this configuration too (e.g. configs/panda_redundant.yaml)",
    )
    p.add_argument("--no-cyclictest", action="store_true", help="compare with the Python sleep loop only")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key (dotted)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def cmd_bench(args: argparse.Namespace) -> int:
    """``nasrem bench``: measure, print the tables, optionally write the JSON report."""
    if args.repeats < 1:
        raise ConfigError("--repeats", f"must be >= 1, got {args.repeats}")
    check_output_folder("--summary", args.summary)
    config = Path(args.config)
    if args.config == DEFAULT_CONFIG and not config.exists():  # run from elsewhere: the checkout's demo
        config = Path(__file__).resolve().parents[1] / DEFAULT_CONFIG
    cfg = load_config(config, args.set)
    others = [load_config(p, args.set) for p in args.also]
    plan = BenchPlan.quick() if args.quick else BenchPlan.full(args.repeats)
    log = None if args.quiet else (lambda m: print(f"nasrem bench: {m}", file=sys.stderr, flush=True))
    report = run_bench(cfg, plan, others, with_cyclictest=not args.no_cyclictest, log=log)
    print(format_report(report))
    if args.summary:
        Path(args.summary).write_text(json.dumps(report, indent=2, default=float) + "\n")
        print(f"report written to {args.summary}")
    return 0

"""``nasrem soak``'s command-line options and the command itself (:mod:`nasrem.cli` adds the sub-command)."""

from __future__ import annotations

import argparse
import math
import sys

from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.run.summary import check_output_folder, report_summary
from nasrem.soak.faults import FAULT_SYNTAX, SoakOptions, parse_cores, parse_fault
from nasrem.soak.report import print_soak_report
from nasrem.soak.runner import run_soak


# -- command line ----------------------------------------------------------------------------------
def add_soak_arguments(p: argparse.ArgumentParser) -> None:
    """The ``nasrem soak`` options (:mod:`nasrem.cli` adds the sub-command, run by :func:`cmd_soak`)."""
    p.add_argument("config", help="a run configuration (YAML), e.g. configs/puma.yaml")
    p.add_argument("--duration", type=float, metavar="S", default=60.0, help="soak length [s] (default 60)")
    p.add_argument("--cores", metavar="0,1", help="pin the node set (and this supervisor) to these CPUs")
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:TARGET@T[:ARG]",
        help=f"inject a fault (repeatable): {FAULT_SYNTAX}",
    )
    p.add_argument("--rerun", default="off", metavar="MODE", help="the Rerun view (default off; see 'nasrem run')")
    p.add_argument("--summary", metavar="PATH", help="write the soak summary as JSON here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key (dotted)")
    p.add_argument(
        "--warmup", type=float, metavar="S", help="memory baseline after this long [s] (default 10%%, 2-90 s)"
    )
    p.add_argument(
        "--recovery-timeout", type=float, default=10.0, metavar="S", help="time a fault has to recover [s] (default 10)"
    )
    p.add_argument("--no-repeat", action="store_true", help="do not repeat the trajectory to fill the soak")
    p.add_argument(
        "--lockstep", action="store_true", help="deterministic: the lockstep clock instead of real time (sensor faults)"
    )
    p.add_argument("--quiet", action="store_true", help="no status line or fault log")


def options_from_args(args: argparse.Namespace) -> SoakOptions:
    """Validate the command line into :class:`SoakOptions` (raises :class:`ConfigError`)."""
    if args.duration is None or not math.isfinite(args.duration) or args.duration <= 0:
        raise ConfigError("--duration", f"must be > 0 [s], got {args.duration}")
    if args.warmup is not None and not 0 <= args.warmup < args.duration:
        raise ConfigError("--warmup", f"must be in [0, duration) [s], got {args.warmup}")
    if not args.recovery_timeout > 0:
        raise ConfigError("--recovery-timeout", f"must be > 0 [s], got {args.recovery_timeout}")
    return SoakOptions(
        duration_s=float(args.duration),
        faults=[parse_fault(t) for t in args.fault],
        cores=parse_cores(args.cores) if args.cores else None,
        warmup_s=args.warmup,
        recovery_timeout_s=float(args.recovery_timeout),
        repeat=not args.no_repeat,
        rerun=args.rerun,
        lockstep=args.lockstep,
    )


def cmd_soak(args: argparse.Namespace) -> int:
    """``nasrem soak``: returns 0 when every safety check passed, 1 otherwise."""
    options = options_from_args(args)
    check_output_folder("--summary", args.summary)
    cfg = load_config(args.config, args.set)
    summary = run_soak(cfg, options, quiet=args.quiet)
    print_soak_report(summary)
    report_summary(summary, args.summary, "nasrem soak: run")
    failed = [k for k, c in summary["checks"].items() if c["safety"] and not c["ok"]]
    if failed:
        print(f"nasrem soak: failed checks: {', '.join(failed)}", file=sys.stderr)
    return 0 if summary["passed"] else 1

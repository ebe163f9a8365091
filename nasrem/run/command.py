"""``nasrem run``'s command-line options and the command itself."""

from __future__ import annotations

import argparse
from typing import Any

from nasrem.config import load_config
from nasrem.errors import ConfigError
from nasrem.initial import initial_configuration
from nasrem.interfaces.vocabulary import CARTESIAN_ALGORITHMS
from nasrem.run.runner import run, run_duration_s
from nasrem.run.summary import check_output_folder, print_summary_table, report_summary
from nasrem.viewer.rerun_mode import parse_rerun_option


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="a run configuration (YAML), e.g. configs/puma.yaml")
    p.add_argument(
        "--duration", type=float, metavar="S", help="run length [s] (default: the config's; 0: until Ctrl-C)"
    )
    p.add_argument("--lockstep", action="store_true", help="the simulated arm's time drives every node")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key (dotted)")
    p.add_argument("--summary", metavar="PATH", help="write the run summary as JSON here")
    p.add_argument(
        "--rerun",
        metavar="MODE",
        help="live view: off | spawn | save[:PATH.rrd|DIR/] | serve[:WEB[:GRPC]] "
        "(default: spawn with a display, else save:runs/<run-id>.rrd)",
    )
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument(
        "--record",
        metavar="PATH",
        help="write the run's native recording (Apache Arrow IPC: every servo cycle's sensors and histories) "
        "for nasrem replay",
    )
    p.add_argument(
        "--bridge",
        choices=("zenoh",),
        help="serve the run over Zenoh beside the node set (the bridge section: loopback, read-only by default)",
    )
    p.add_argument(
        "--idle",
        action="store_true",
        help="no trajectory: hold the start configuration and wait for commands (nasrem.connect()), until Ctrl-C",
    )
    p.add_argument(
        "--skip-robot-check", action="store_true", help="no self-test of the robot before the first torque (experts)"
    )


def idle(cfg: dict[str, Any]) -> dict[str, Any]:
    """``--idle``: the run holds its start configuration (a joint plan of one waypoint) until stopped,
    and takes its motion from Level-2 commands. A force task has no plan to wait in: refused."""
    if cfg["td"]["servo_algorithm"] == "hybrid_force":
        raise ConfigError("--idle", "td.servo_algorithm hybrid_force runs a force task, not commands; pick another law")
    q0 = [float(x) for x in initial_configuration(cfg)]
    td = {**cfg["td"], "trajectory": {**cfg["td"]["trajectory"], "space": "joint", "generate": "none"}}
    td["trajectory"].update(waypoints=[q0], segment_s=[1.0], dwell_s=0.0)
    if td["servo_algorithm"] in CARTESIAN_ALGORITHMS:
        raise ConfigError(
            "--idle", f"commands are joint plans; td.servo_algorithm {td['servo_algorithm']} is Cartesian"
        )
    return {**cfg, "td": td, "duration_s": 0.0}


def cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.set)
    if getattr(args, "skip_robot_check", False):
        cfg["robot_check"] = False
    if args.lockstep:
        cfg["clock"] = "lockstep"
    if getattr(args, "idle", False):
        cfg = idle(cfg)
    if args.duration is not None and args.duration < 0:
        raise ConfigError("--duration", f"must be >= 0 [s], got {args.duration}")
    duration = run_duration_s(cfg, args.duration)
    mode = parse_rerun_option(args.rerun)
    bridge = getattr(args, "bridge", None)
    if bridge is not None:
        from nasrem.bridge.settings import check_bridge

        check_bridge(cfg["bridge"])  # before any process starts
    record = getattr(args, "record", None)
    check_output_folder("--record", record)
    check_output_folder("--summary", args.summary)
    summary = run(cfg, duration, quiet=args.quiet, rerun=mode, record=record, bridge=bridge is not None)
    print_summary_table(summary)
    if "viewer" in summary:
        print(f"viewer: {summary['viewer']['how_to_open']}")
    return report_summary(summary, args.summary)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the node set of a configuration")
    add_run_arguments(p)
    p.set_defaults(func=cmd_run)

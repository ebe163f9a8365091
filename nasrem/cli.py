"""The ``nasrem`` command line (also ``python -m nasrem``).

The command table is :data:`_EXTRA_COMMANDS` (after ``robot``). ``bench`` and ``soak`` are added here
from their modules' option helpers and command functions (``add_bench_arguments`` / ``cmd_bench``,
``add_soak_arguments`` / ``cmd_soak``); ``run``, ``set`` and ``teleop`` add themselves through their
module's ``register(sub)``. No module behind a command imports this one or has a ``main()`` of its
own: :func:`main` is the one entry point.

User mistakes (a bad config, an unknown robot, a missing file) end with one line on stderr naming
what is wrong and exit code 2, never a traceback; runtime faults exit 1 with a one-line reason.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from nasrem.errors import NasremError


def _cmd_robot_export(args: argparse.Namespace) -> int:
    import nasrem
    from nasrem.run.summary import check_output_folder

    check_output_folder("--mjcf", args.mjcf)
    check_output_folder("--urdf", args.urdf)
    robot = nasrem.load_robot(args.name)
    if not (args.mjcf or args.urdf):
        print(robot.to_mjcf(), end="")
        return 0
    if args.mjcf:
        Path(args.mjcf).write_text(robot.to_mjcf())
        print(f"wrote {args.mjcf} (MJCF, {robot.dof} joints)")
    if args.urdf:
        Path(args.urdf).write_text(robot.to_urdf())
        print(f"wrote {args.urdf} (URDF, {robot.dof} joints)")
    return 0


def _cmd_robot_list(args: argparse.Namespace) -> int:
    from nasrem.description import RobotDescription, available_robots

    for name in available_robots():
        desc = RobotDescription.load(name)
        kind = "dynamics" if desc.has_dynamics else "kinematics only"
        convention = {"standard": "standard DH", "modified": "modified DH", "whitney_lozinski": "Whitney-Lozinski"}
        print(f"{name:10s} {desc.dof} DOF, {convention.get(desc.convention, desc.convention)}, {kind}")
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nasrem")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nasrem", description="The servo level of the NASREM architecture (NIST TN 1258)."
    )
    parser.add_argument("--version", action="version", version=f"nasrem {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    robot = sub.add_parser("robot", help="robot descriptions: list, export MJCF/URDF")
    robot_sub = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION")
    export = robot_sub.add_parser("export", help="write the MJCF and/or URDF of a robot")
    export.add_argument("name", help="a shipped robot (see 'nasrem robot list') or a path to a robot YAML")
    export.add_argument("--mjcf", metavar="FILE", help="write the MuJoCo model here")
    export.add_argument("--urdf", metavar="FILE", help="write the URDF here")
    export.set_defaults(func=_cmd_robot_export)
    lst = robot_sub.add_parser("list", help="list the shipped robots")
    lst.set_defaults(func=_cmd_robot_list)
    check = robot_sub.add_parser("check", help="the robot's self-test: model against plant and finite differences")
    check.add_argument("robot", help="a shipped robot, a robot YAML, URDF or MJCF file")
    check.add_argument("--base-link", metavar="LINK", help="the chain's first link (URDF/MJCF)")
    check.add_argument("--tip-link", metavar="LINK", help="the chain's last link (URDF/MJCF)")
    check.set_defaults(func=_cmd_robot_check)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


def _cmd_robot_check(args: argparse.Namespace) -> int:
    from nasrem.run.robot_check import cmd_robot_check

    return cmd_robot_check(args)


def _register_run(sub: argparse._SubParsersAction) -> None:
    from nasrem.run.command import register

    register(sub)


def _cmd_clean(args: argparse.Namespace) -> int:
    from nasrem.gds.cleanup import clean_orphans, find_orphans

    if args.runs:
        from nasrem.viewer.rerun_mode import RUNS_DIR, recordings

        kept = recordings()
        size_mb = sum(f.stat().st_size for f in kept) / 1e6
        for rrd in kept:
            if not args.dry_run:
                rrd.unlink(missing_ok=True)
        verb = "would remove" if args.dry_run else "removed"
        print(f"{verb} {len(kept)} recording(s) under {RUNS_DIR}/ ({size_mb:.1f} MB)")

    if args.dry_run:
        found = find_orphans()
        for s in found:
            print(f"would remove {s.name} ({s.reason})")
        print(f"{len(found)} orphaned segment(s)")
        return 0
    removed = clean_orphans()
    for s in removed:
        print(f"removed {s.name} ({s.reason})")
    print(f"{len(removed)} orphaned segment(s) removed")
    return 0


def _register_clean(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("clean", help="remove shared-memory segments of runs whose supervisor died")
    p.add_argument("--dry-run", action="store_true", help="only list them")
    p.add_argument("--runs", action="store_true", help="also remove the recordings under runs/ (the viewer's default)")
    p.set_defaults(func=_cmd_clean)


def _cmd_inspect(args: argparse.Namespace) -> int:
    if args.segment is not None and args.segment.startswith("zenoh:"):
        return _inspect_over_zenoh(args.segment, args.once, args.interval)
    from nasrem.gds.inspect import inspect_main

    return int(inspect_main(args.segment, once=args.once, interval_s=args.interval) or 0)


def _inspect_over_zenoh(target: str, once: bool, interval_s: float) -> int:
    """``nasrem inspect zenoh:<endpoint>``: the same text, from a run's bridge on another host."""
    import time

    import nasrem

    with nasrem.connect(target) as arm:
        while True:
            text = arm.inspect()
            if once:
                print(text)
                return 0
            print("\x1b[H\x1b[2J" + text, flush=True)
            time.sleep(interval_s)


def _register_inspect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="attach read-only to a running system and print its records live")
    p.add_argument(
        "segment",
        nargs="?",
        help="segment name (default: the only live run; else the list of segments), or zenoh:<endpoint> for a "
        "run's bridge on another host",
    )
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--interval", type=float, default=0.5, metavar="S", help="refresh period [s]")
    p.set_defaults(func=_cmd_inspect)


def _register_set(sub: argparse._SubParsersAction) -> None:
    from nasrem.operator.set_command import register

    register(sub)


def _register_stop(sub: argparse._SubParsersAction) -> None:
    from nasrem.run.stopping import register

    register(sub)


def _cmd_teleop(args: argparse.Namespace) -> int:
    """``nasrem teleop``: the device of a run on this host, or (``zenoh:<endpoint>``) through its bridge."""
    target = args.target or ""
    if target.startswith("zenoh:"):
        if args.segment is not None:
            from nasrem.errors import UsageError

            raise UsageError("teleop: give either zenoh:<endpoint> or --segment, not both")
        from nasrem.bridge.teleop import cmd_remote_teleop

        return cmd_remote_teleop(args)
    from nasrem.operator.teleop import cmd_teleop

    return cmd_teleop(args)


def _register_teleop(sub: argparse._SubParsersAction) -> None:
    from nasrem.operator.teleop import register

    register(sub).set_defaults(func=_cmd_teleop)


def _register_soak(sub: argparse._SubParsersAction) -> None:
    from nasrem.soak.command import add_soak_arguments, cmd_soak

    p = sub.add_parser("soak", help="a long real-time run with fault injection, memory and recovery checks")
    add_soak_arguments(p)
    p.set_defaults(func=cmd_soak)


def _register_bench(sub: argparse._SubParsersAction) -> None:
    from nasrem.bench.command import add_bench_arguments, cmd_bench

    p = sub.add_parser("bench", help="measure the figures of the project side by side (--quick: under a minute)")
    add_bench_arguments(p)
    p.set_defaults(func=cmd_bench)


def _register_replay(sub: argparse._SubParsersAction) -> None:
    from nasrem.run.replay import register

    register(sub)


def _register_bridge(sub: argparse._SubParsersAction) -> None:
    from nasrem.bridge.command import register

    register(sub)


#: Sub-command registrations contributed by other modules (run, clean, inspect, ...).
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _register_run,
    _register_clean,
    _register_inspect,
    _register_set,
    _register_stop,
    _register_teleop,
    _register_soak,
    _register_bench,
    _register_replay,
    _register_bridge,
]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except NasremError as exc:
        print(f"nasrem: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("nasrem: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

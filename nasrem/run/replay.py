"""``nasrem replay RECORDING``: a recorded run's sensor stream back through SP, WM and TD, compared with
what they decided then.

The node set runs in lockstep with the arm replaced by the recording (:mod:`nasrem.replay.source_node`),
under the recorded configuration (or ``--config``), with ``--set`` changes; every field of ``hist.sp``
and ``hist.servo`` is compared with the recording's, cycle by cycle (:mod:`nasrem.replay.compare`). With
the recorded configuration a lockstep recording replays bit for bit (``replay.identical: true``). With
changed settings the replay is open loop (the recorded sensors do not react to the changed torques);
``--resimulate`` instead runs the plant again from the recording's configuration and start state with the
changes, compared the same way. Exit 0 when the replay ran (``--fail-on-difference``: 1 when it differs),
2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from nasrem.config import load_config
from nasrem.config.validation import parse_override
from nasrem.errors import ConfigError
from nasrem.inprocess import InProcessNodeSet
from nasrem.interfaces.recording import CONSUMED, Recording, RecordingError, read_recording
from nasrem.replay.compare import ReplayComparison
from nasrem.requests import revalidate
from nasrem.run.as_consumed import replay_as_consumed
from nasrem.run.summary import check_output_folder, report_summary


def replay_config(rec: Recording, config: str | None, sets: list[str]) -> dict[str, Any]:
    """The configuration a replay runs: the recording's (or ``config``), with ``sets`` applied."""
    if config is not None:
        cfg = load_config(config, sets)
        if str(cfg["robot"]) != str(rec.config["robot"]) or cfg["dof"] != rec.config["dof"]:
            raise RecordingError(
                rec.path,
                f"a recording of robot {rec.config['robot']} ({rec.config['dof']} joints); {config} runs "
                f"{cfg['robot']} ({cfg['dof']} joints)",
            )
    else:
        cfg = dict(rec.config)
        for item in sets:
            key, value = parse_override(item)
            if key == "robot" or key.startswith("robot."):
                raise ConfigError("--set", f"{key}: a replay runs the recorded robot")
            try:
                cfg = revalidate(cfg, key, value)
            except ConfigError as exc:
                raise exc.with_source("--set") from None
    cfg["start_q"] = rec.config.get("start_q")
    cfg["clock"] = "lockstep"
    cfg["robot_check"] = False  # (the recorded run checked its robot; the replay drives no plant)
    return cfg


def run_replay(
    path: str,
    config: str | None = None,
    sets: list[str] | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
    rate: float = 0.0,
    resimulate: bool = False,
    rerun: Any = None,
    quiet: bool = True,
    step: TextIO | None = None,
    lockstep: bool = False,
) -> dict[str, Any]:
    """Replay (or re-simulate) a recording; the run summary with its ``replay`` section. ``step``: a
    stream of lines (stdin for ``--step``): the replay runs to ``from_s`` and then advances a cycle per
    empty line, N cycles for a line ``N``, to the end for ``c`` or at the end of the stream.

    A real-time recording with its nodes' consumed inputs is replayed input by input
    (:mod:`nasrem.run.as_consumed`: each node's recorded cycles, fed the versions they consumed),
    unless ``lockstep`` (the node set in lockstep, each node taking the lockstep's versions), a
    re-simulation, ``step`` or a viewer asks for the node set's processes."""
    from nasrem.run import run

    rec = read_recording(path)
    cfg = replay_config(rec, config, sets or [])
    rate_hz = float(cfg["servo"]["rate_hz"])
    if rate_hz != float(rec.config["servo"]["rate_hz"]):
        raise ConfigError("servo.rate_hz", f"the recording runs at {rec.config['servo']['rate_hz']} Hz, not {rate_hz}")
    last = int(rec.ticks[-1])
    from_tick = 0 if from_s is None else round(from_s * rate_hz)
    to_tick = last if to_s is None else min(last, round(to_s * rate_hz))
    if not 0 <= from_tick <= to_tick:
        raise ConfigError("--from", f"expected 0 <= --from <= --to within the recording's {last / rate_hz:g} s")
    if resimulate and step is not None:
        raise ConfigError("--step", "steps through a replay, not a re-simulation")
    if not resimulate:
        cfg["replay"] = {"path": str(Path(path).resolve()), "rate": rate, "step": step is not None}
    viewer = rerun is not None and getattr(rerun, "enabled", False)
    consumed = any(s.startswith(CONSUMED) for s in rec.streams)
    if consumed and rec.meta.get("clock") == "realtime" and not (lockstep or resimulate or step or viewer):
        return _replay_as_consumed(rec, path, cfg, from_tick, to_tick, rate, quiet)
    comparison = ReplayComparison(rec, from_tick, to_tick, "resimulate" if resimulate else "replay")
    stepper = _Stepper(step, from_tick, to_tick) if step is not None else None

    def on_poll(sup: Any, mon: Any, health: Any) -> None:
        if not comparison.readers:
            comparison.attach(sup.gds)
        comparison.drain()
        if stepper is not None:
            stepper.poll(sup.gds, comparison, mon.last_tick)

    def on_end(sup: Any, mon: Any, summary: dict[str, Any]) -> None:
        if not comparison.readers:
            comparison.attach(sup.gds)
        comparison.drain()
        summary["replay"] = {"recording": str(path), "fed": "lockstep", **comparison.summary()}

    # the recording's consumed inputs are held against the replay's own
    return run(
        cfg, to_tick / rate_hz, quiet=quiet, on_poll=on_poll, on_end=on_end, rerun=rerun, log_consumption=consumed
    )


def _replay_as_consumed(
    rec: Recording, path: str, cfg: dict[str, Any], from_tick: int, to_tick: int, rate: float, quiet: bool
) -> dict[str, Any]:
    """A real-time recording replayed input by input, in this process (``run_replay``)."""
    comparison = ReplayComparison(rec, from_tick, to_tick, "replay")
    t0 = time.monotonic()

    def every(ns: InProcessNodeSet) -> None:
        if not comparison.readers:
            comparison.attach(ns.gds)
        comparison.drain()
        if not quiet:
            print(f"nasrem: replayed to cycle {comparison.last_cycle} of {to_tick}", file=sys.stderr, flush=True)

    ns, figures = replay_as_consumed(rec, cfg, to_tick, rate, every)
    try:
        every(ns)
        replay = {"recording": str(path), "fed": "as_consumed", **figures, **comparison.summary()}
    finally:
        ns.close()
    return {"exit_code": 0, "stop_reason": "", "wall_s": round(time.monotonic() - t0, 3), "replay": replay}


class _Stepper:
    """``--step``: moves replay.control's allowed tick on by the lines read from ``stream`` (a thread
    reads them, the supervisor's poll publishes), and says where the replay is after each step."""

    def __init__(self, stream: TextIO, from_tick: int, to_tick: int) -> None:
        self.allowed = from_tick
        self.to_tick = to_tick
        self.published = -2
        self.reported = -2
        self._lock = threading.Lock()
        print(
            f"stepping: the replay runs to cycle {from_tick}, then Enter = one cycle, N = N cycles, c = to the end",
            flush=True,
        )
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream: TextIO) -> None:
        for line in stream:
            text = line.strip().lower()
            with self._lock:
                if text == "c":
                    self.allowed = self.to_tick
                elif text.isdigit():
                    self.allowed = min(self.to_tick, self.allowed + int(text))
                elif not text:
                    self.allowed = min(self.to_tick, self.allowed + 1)
            if self.allowed >= self.to_tick:
                break
        with self._lock:  # the end of the stream: run on to the end
            self.allowed = self.to_tick

    def poll(self, gds: Any, comparison: ReplayComparison, last_tick: int) -> None:
        with self._lock:
            allowed = self.allowed
        if allowed != self.published:
            w = gds.writer("replay.control")
            w.value["allowed_tick"] = allowed
            w.publish(allowed)
            self.published = allowed
        if last_tick >= self.published and self.reported != self.published:
            self.reported = self.published
            f = comparison.first
            where = (
                "identical so far"
                if f is None
                else f"first difference at cycle {f['cycle']}: {f['record']}.{f['field']}"
            )
            print(f"cycle {last_tick}: {where}", flush=True)


def print_replay(r: dict[str, Any]) -> None:
    rp = r["replay"]
    what = "re-simulation" if rp["mode"] == "resimulate" else "replay (open loop)"
    if rp.get("fed") == "as_consumed":
        what = "replay (open loop, each node fed the input versions it consumed in the recorded run)"
    if rp["identical"]:
        print(
            f"{what}: identical to the recording over {rp['cycles_compared']} cycles "
            "(every field of hist.sp and hist.servo)"
        )
        return
    f = rp["first_difference"]
    where = f"first at cycle {f['cycle']} ({f['t_s']} s): {f['record']}.{f['field']}" if f else "no differing field"
    print(f"{what}: differs from the recording over {rp['cycles_compared']} of {rp['cycles_expected']} cycles; {where}")
    for stream, fields in rp["differing_cycles"].items():
        top = sorted(fields.items(), key=lambda kv: -kv[1])[:6]
        print(f"  {stream}: cycles differing per field: " + ", ".join(f"{k} {v}" for k, v in top))
    print("  torque difference max [N m]: " + " ".join(f"{x:.4g}" for x in rp["max_abs_torque_difference_nm"]))
    print(
        "  torque difference RMS [N m]: "
        + " ".join(f"{x:.4g}" for x in rp["rms_torque_difference_nm"] if x is not None)
    )
    h = rp["holds"]
    print(
        f"  hold cycles: recorded {h['recorded']}, replayed {h['replayed']} "
        f"({h['appeared']} appeared, {h['disappeared']} disappeared)"
    )
    if rp.get("attribution") and rp["recorded_clock"] == "realtime":
        print(f"  first deciding difference at cycle {rp['attribution']['cycle']}: {rp['attribution']['cause']}")
    c = rp.get("consumed")
    if c and not c["identical"] and c["first_difference"]:
        d = c["first_difference"]
        counts = ", ".join(f"{node} {sum(v.values())}" for node, v in sorted(c["differing_cycles"].items()))
        print(
            f"  inputs consumed otherwise than in the replay, samples per node: {counts}; first at sample "
            f"{d['sample']}: {d['node']} took {d['input']} of tick {d['recorded_tick']}, the replay of tick "
            f"{d['replayed_tick']}"
        )
    if any(rp["missing_samples"].values()):
        print(f"  samples without a recorded row: {rp['missing_samples']}")
    if rp.get("fields_not_recorded"):
        print(f"  fields the recording has not (an earlier nasrem made it): {rp['fields_not_recorded']}")


def cmd_replay(args: argparse.Namespace) -> int:
    if args.rate is not None and args.rate < 0:
        raise ConfigError("--rate", f"must be >= 0, got {args.rate}")
    check_output_folder("--summary", args.summary)
    from nasrem.viewer.rerun_mode import parse_rerun_option

    summary = run_replay(
        args.recording,
        config=args.config,
        sets=args.set,
        from_s=args.from_s,
        to_s=args.to_s,
        rate=args.rate or 0.0,
        resimulate=args.resimulate,
        rerun=parse_rerun_option(args.rerun or "off"),
        quiet=args.quiet or args.step,
        step=sys.stdin if args.step else None,
        lockstep=args.lockstep,
    )
    print_replay(summary)
    if report_summary(summary, args.summary, "nasrem: replay"):
        return int(summary["exit_code"])
    return 1 if args.fail_on_difference and not summary["replay"]["identical"] else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="a recorded run's sensor stream back through SP, WM and TD, compared")
    p.add_argument("recording", help="a recording of nasrem run --record PATH")
    p.add_argument("--config", help="run this configuration instead of the recorded one (same robot)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change a key for the replay")
    p.add_argument("--from", dest="from_s", type=float, metavar="S", help="compare from this time [s]")
    p.add_argument("--to", dest="to_s", type=float, metavar="S", help="replay and compare up to this time [s]")
    p.add_argument(
        "--rate", type=float, metavar="R", help="pace at R times the servo rate (default 0: as fast as it goes)"
    )
    p.add_argument(
        "--step", action="store_true", help="run to --from, then a cycle per Enter (N: N cycles, c: to the end)"
    )
    p.add_argument(
        "--resimulate", action="store_true", help="run the plant again with the changes (closed loop) instead"
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="a real-time recording: run the node set in lockstep (each node takes the lockstep's input "
        "versions) instead of feeding each node the versions it consumed",
    )
    p.add_argument("--summary", metavar="PATH", help="write the summary (with its replay section) as JSON here")
    p.add_argument("--rerun", metavar="MODE", help="live view of the replay, as for nasrem run (default off)")
    p.add_argument("--fail-on-difference", action="store_true", help="exit 1 when the replay differs")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.set_defaults(func=cmd_replay)

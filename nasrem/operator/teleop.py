"""``nasrem teleop``: a person drives the input device from the keyboard (§2.4.1).

Run it in a second terminal next to a run whose ``operator.input`` is ``keyboard``; or, on another host,
``nasrem teleop zenoh:<endpoint>`` next to a run whose ``operator.input`` is ``remote``, through the
run's Zenoh bridge (:mod:`nasrem.bridge.teleop`). Keys move the commanded pose in C_o by ``--step`` per
press (metres, or radians for the rotation keys); the operator process turns the offsets into z_0, ż_0
on ``op.setpoint``:

==========  =======================
key         C_o direction
==========  =======================
w / s       +x / -x
a / d       +y / -y
r / f       +z / -z
i / k       +rx / -rx
j / l       +ry / -ry
u / o       +rz / -rz
+ (=) / -   press harder / lighter by ``--force-step`` newtons along ``td.force.direction``
            (``hybrid_force``: the operator's f_0; from zero, the tool first comes down slowly until it
            touches; back to zero releases, and the tool stays where it is)
space       back to where the device was engaged (the start pose), no press
x           stop the run: the arm comes to rest and holds (as ``nasrem stop``); remote: let go of the
            device (the set point holds where it is) and quit
q           quit
==========  =======================
"""

from __future__ import annotations

import argparse
import sys
import termios
import tty
from collections.abc import Callable
from typing import Protocol

import numpy as np

from nasrem.errors import UsageError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status
from nasrem.operator.set_command import live_segment
from nasrem.requests import attach_as
from nasrem.runtime.stop_request import request_stop

KEYMAP = {
    "w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "r": (2, 1.0), "f": (2, -1.0),
    "i": (3, 1.0), "k": (3, -1.0), "j": (4, 1.0), "l": (4, -1.0), "u": (5, 1.0), "o": (5, -1.0),
}  # fmt: skip


class DeviceSink(Protocol):
    """Where the device's value goes: ``op.device`` on this host, or a run's bridge over Zenoh."""

    def send(self, seq: int, offset: np.ndarray, press_n: float) -> None: ...


class LocalDevice:
    """``op.device`` of a run on this host, written as process ``teleop`` (its writer with ``operator.input``
    ``keyboard``)."""

    def __init__(self, gds: GlobalDataSystem) -> None:
        self.out = gds.writer("op.device")

    def send(self, seq: int, offset: np.ndarray, press_n: float) -> None:
        v = self.out.value
        v["seq"] = seq
        v["offset"][:] = offset
        v["press_n"] = press_n
        v["engaged"] = True
        self.out.publish(seq, Status.OK)


class KeyboardDevice:
    """Key presses → offsets in C_o, sent to ``out``: a :class:`DeviceSink`, or a run's global data system
    attached as process ``teleop`` (then ``op.device``)."""

    def __init__(self, out: GlobalDataSystem | DeviceSink, step: float, force_step: float = 5.0) -> None:
        self.out: DeviceSink = LocalDevice(out) if isinstance(out, GlobalDataSystem) else out
        self.step = step
        self.force_step = force_step
        self.offset = np.zeros(6)
        self.press_n = 0.0
        self.presses = 0

    def press(self, key: str) -> bool:
        """Apply one key; False for quit."""
        if key == "q":
            return False
        if key == "x":
            return True  # the stop is the caller's (it signals the run)
        if key == " ":
            self.offset[:] = 0.0
            self.press_n = 0.0
        elif key in ("+", "="):
            self.press_n += self.force_step
        elif key == "-":
            self.press_n = max(0.0, self.press_n - self.force_step)
        elif key in KEYMAP:
            axis, sign = KEYMAP[key]
            self.offset[axis] += sign * self.step
        else:
            return True
        self.presses += 1
        self.out.send(self.presses, self.offset, self.press_n)
        return True


def require_terminal() -> None:
    if not sys.stdin.isatty():
        raise UsageError("teleop reads single key presses from a terminal, and stdin is not one: run it in a terminal")


def drive(device: KeyboardDevice, on_stop: Callable[[], str], ready: str = "") -> None:
    """Read keys from the terminal into ``device`` until ``q``, ``x`` (then ``on_stop()``'s text is
    printed) or the terminal closes; the offsets and press on one status line. ``ready`` is printed
    once keys are read one by one: switching the terminal over discards what was typed before it."""
    print(__doc__.split("\n\n", 2)[2].strip() if __doc__ else "", file=sys.stderr)
    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        if ready:
            print(ready, file=sys.stderr)
        while (key := sys.stdin.read(1)) and device.press(key):  # "": the terminal closed
            if key == "x":
                sys.stderr.write("\n" + on_stop() + "\n")
                break
            o = device.offset
            sys.stderr.write(
                f"\roffset xyz {o[0]:+.3f} {o[1]:+.3f} {o[2]:+.3f} m  rpy {o[3]:+.3f} {o[4]:+.3f} {o[5]:+.3f}"
                f"  press {device.press_n:.1f} N"
            )
            sys.stderr.flush()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        sys.stderr.write("\n")


#: A key press's displacement when neither --step nor the run says [m | rad].
DEFAULT_STEP = 0.01


def run_keyboard_step(gds: GlobalDataSystem) -> float:
    """The run's ``operator.keyboard_step`` [m | rad], from the operator's parameters (``op.params``)."""
    reader = gds.reader("op.params")
    value = reader.new_value()
    meta = reader.read(value)
    step = float(value["keyboard_step"]) if meta.seq and meta.consistent else 0.0
    return step if step > 0.0 else DEFAULT_STEP


def cmd_teleop(args: argparse.Namespace) -> int:
    """``nasrem teleop [SEGMENT]``: the device of a run on this host (``zenoh:<endpoint>``: the bridge's
    client, :func:`nasrem.bridge.teleop.cmd_remote_teleop`, dispatched by the command line)."""
    require_terminal()
    segment = live_segment(args.target or args.segment)
    probe = GlobalDataSystem.attach_any(segment, process="teleop")
    writer = probe.layout.record("op.device").writer
    probe.close()
    if writer != "teleop":
        raise UsageError(
            f"operator.input: this run's input device is remote (op.device is written by its {writer}): "
            "drive it with nasrem teleop zenoh:<endpoint> through the run's bridge"
        )
    gds = attach_as(segment, "teleop")
    try:
        step = args.step if args.step is not None else run_keyboard_step(gds)
        drive(KeyboardDevice(gds, step, args.force_step), lambda: request_stop(segment))
    finally:
        gds.close()
    return 0


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "teleop",
        help="drive the operator's input device from the keyboard (here, or zenoh:<endpoint> from another host)",
    )
    p.add_argument(
        "target",
        nargs="?",
        help="the run's segment (default: the only live one), or zenoh:<endpoint> for a run's bridge on another "
        "host (operator.input: remote, bridge.commands: true)",
    )
    p.add_argument("--segment", help="the run's segment (as TARGET)")
    p.add_argument(
        "--step",
        type=float,
        default=None,
        metavar="M",
        help="displacement per key press [m or rad] (default: the run's operator.keyboard_step; 0.01 over zenoh)",
    )
    p.add_argument(
        "--force-step", type=float, default=5.0, metavar="N", help="press force per + or - (hybrid_force) [N]"
    )
    p.add_argument("--name", help="zenoh: the client's name at the bridge (default: teleop-<pid>)")
    p.add_argument("--user", help="zenoh: the user name, when the bridge asks for authentication")
    p.add_argument("--password", help="zenoh: the password, with --user")
    p.set_defaults(func=cmd_teleop)
    return p

"""``nasrem teleop``: a person drives the input device from the keyboard (§2.4.1).

Run it in a second terminal next to a run whose ``operator.input`` is ``keyboard``. Keys move the
commanded pose in C_o by ``--step`` per press (metres, or radians for the rotation keys); the operator
process turns the offsets into z_0, ż_0 on ``op.setpoint``:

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
space       back to the start pose, no press
x           stop the run: the arm comes to rest and holds (as ``nasrem stop``)
q           quit
==========  =======================
"""

from __future__ import annotations

import argparse
import sys
import termios
import tty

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


class KeyboardDevice:
    """Key presses → offsets in C_o, published on ``op.device`` (as process ``teleop``)."""

    def __init__(self, gds: GlobalDataSystem, step: float, force_step: float = 5.0) -> None:
        self.out = gds.writer("op.device")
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
        v = self.out.value
        v["seq"] = self.presses
        v["offset"][:] = self.offset
        v["press_n"] = self.press_n
        v["engaged"] = True
        self.out.publish(self.presses, Status.OK)
        return True


def cmd_teleop(args: argparse.Namespace) -> int:
    if not sys.stdin.isatty():
        raise UsageError("teleop reads single key presses from a terminal, and stdin is not one: run it in a terminal")
    segment = live_segment(args.segment)
    gds = attach_as(segment, "teleop")
    device = KeyboardDevice(gds, args.step, args.force_step)
    print(__doc__.split("\n\n", 2)[2].strip() if __doc__ else "", file=sys.stderr)
    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while (key := sys.stdin.read(1)) and device.press(key):  # "": the terminal closed
            if key == "x":
                sys.stderr.write("\n" + request_stop(segment) + "\n")
                break
            o = device.offset
            sys.stderr.write(
                f"\roffset xyz {o[0]:+.3f} {o[1]:+.3f} {o[2]:+.3f} m  rpy {o[3]:+.3f} {o[4]:+.3f} {o[5]:+.3f}"
                f"  press {device.press_n:.1f} N"
            )
            sys.stderr.flush()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        gds.close()
        sys.stderr.write("\n")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", help="drive the operator's input device from the keyboard")
    p.add_argument("--segment", help="the run's segment (default: the only live one)")
    p.add_argument("--step", type=float, default=0.01, metavar="M", help="displacement per key press [m or rad]")
    p.add_argument(
        "--force-step", type=float, default=5.0, metavar="N", help="press force per + or - (hybrid_force) [N]"
    )
    p.set_defaults(func=cmd_teleop)

"""``nasrem teleop zenoh:<endpoint>``: the keyboard device of :mod:`nasrem.operator.teleop` on another
host, through the run's bridge (``operator.input: remote``, ``bridge.commands: true``): the same keys,
each value sent as a remote input device's (:mod:`nasrem.bridge.remote_device`). A refusal (a read-only
bridge, a run whose device is local, another client holding the device) is printed with the bridge's
reason and exits 2; nothing moves. ``x`` (and ``q``) let go of the device: the set point holds where it is.
"""

from __future__ import annotations

import argparse
import os

from nasrem.bridge.remote import RemoteArm
from nasrem.operator.teleop import DEFAULT_STEP, KeyboardDevice, drive, require_terminal


def cmd_remote_teleop(args: argparse.Namespace) -> int:
    require_terminal()
    endpoint = str(args.target)[len("zenoh:") :]
    name = args.name or f"teleop-{os.getpid()}"
    with RemoteArm(endpoint, name=name, user=args.user, password=args.password) as arm, arm.input_device() as device:
        drive(
            KeyboardDevice(device, args.step if args.step is not None else DEFAULT_STEP, args.force_step),
            lambda: "let go of the input device: the set point holds where it is (stop the run on its host)",
            ready=f"nasrem teleop: {name} holds the input device of run {arm.run} at {endpoint}",
        )
    return 0

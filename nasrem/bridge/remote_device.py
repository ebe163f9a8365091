"""A remote input device: the client's side of :mod:`nasrem.bridge.device`.

``arm.input_device()`` on a :class:`~nasrem.bridge.remote.RemoteArm` takes the run's input device
(``operator.input: remote``, ``bridge.commands: true``; refused with the bridge's reason otherwise, or
while another client holds it) and returns a :class:`RemoteInputDevice`: :meth:`~RemoteInputDevice.send`
puts the device's value (offsets from where it was engaged in C_o, a press force) on
``nasrem/<run>/device``, and a thread of its own repeats it every :data:`~nasrem.bridge.device.HEARTBEAT_S`
so that the bridge can tell a silent client from one that has nothing new to say. The client's
liveliness token is the arm's (``nasrem/<run>/client/<name>``): when this process dies or its session is
lost, the bridge holds the set point and frees the device.
"""

from __future__ import annotations

import atexit
import contextlib
import threading
from typing import TYPE_CHECKING, Any

import numpy as np

from nasrem.bridge.device import HEARTBEAT_S
from nasrem.bridge.payload import DEVICE_SCHEMA, device_sample, dumps, encoding
from nasrem.client.local import ClientError

if TYPE_CHECKING:
    from nasrem.bridge.remote import RemoteArm


class DeviceRefused(ClientError):
    """The bridge refused the input device (read-only, not a remote-device run, or held by another client)."""

    exit_code = 2


class RemoteInputDevice:
    """The run's input device, held by this client (see the module docstring); ``close()`` lets go of it
    (the set point holds where it is)."""

    def __init__(self, arm: RemoteArm, heartbeat_s: float = HEARTBEAT_S) -> None:
        answer = arm._command("take_device")
        if answer["status"] != "ok":
            raise DeviceRefused(f"the bridge refused the input device: {answer['status']}: {answer['message']}")
        self.arm = arm
        self.seq = 0
        self.offset = np.zeros(6)
        self.press_n = 0.0
        self._lock = threading.Lock()
        self._pub = arm.session.declare_publisher(f"{arm.prefix}/device", encoding=encoding(DEVICE_SCHEMA))
        self._put()  # engaged at zero offsets: where the set point is
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._heartbeat, args=(heartbeat_s,), name="device-heartbeat")
        self._thread.daemon = True
        self._thread.start()
        self._closed = False
        atexit.register(self.close)  # before the arm's session closes (atexit runs the newest first)

    def send(self, seq: int, offset: Any, press_n: float) -> None:
        """The device's new value: ``offset`` the 6 displacements in C_o [m, rad], ``press_n`` [N]."""
        with self._lock:
            self.seq = int(seq)
            self.offset[:] = np.asarray(offset, dtype=float)
            self.press_n = float(press_n)
            self._put()

    def _put(self) -> None:
        self._pub.put(dumps(device_sample(self.arm.name, self.seq, self.offset, self.press_n)))

    def _heartbeat(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            with self._lock:
                if self._stop.is_set():
                    return
                self._put()

    def close(self) -> None:
        """Let go of the device: the bridge holds the set point and frees it for another client."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        self._stop.set()
        self._thread.join(timeout=1.0)
        with contextlib.suppress(Exception):
            self.arm._command("release_device")
        with contextlib.suppress(Exception):
            self._pub.undeclare()

    def __enter__(self) -> RemoteInputDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

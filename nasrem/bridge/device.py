"""A remote input device through the bridge: the one writer of ``op.device`` in a run whose
``operator.input`` is ``remote`` (``nasrem teleop zenoh:<endpoint>`` on another host).

A client takes the device (``take_device`` on ``nasrem/<run>/query/command``; one client at a time,
and only with ``bridge.commands: true``), then puts its value on ``nasrem/<run>/device``
(``nasrem.device/1``, :func:`nasrem.bridge.payload.device_sample`) at every change and as a heartbeat
every :data:`HEARTBEAT_S`. The bridge writes each new value on ``op.device``, engaged, its offsets counted
from the client's value at the engagement (the first sample after taking the device or after a hold),
so that the operator node, clutching there, moves nothing when a device engages. It writes the
device disengaged (``engaged`` 0: the operator node holds the set point where it is, at zero rate) when

- the holder's liveliness token vanishes (it died, or Zenoh declared its session lost), in the Zenoh
  callback that says so; the device is then free for another client;
- no sample of the holder came for ``bridge.device_timeout_s`` (a hung client, or a session Zenoh has
  not declared lost yet: that takes its lease, 10 s); the holder's next sample engages it again;
- the holder lets go (``release_device``, a client's close) or asks for it (``engaged: false``);
- a bridge starts and finds it engaged (its predecessor was killed before it could let go), or stops.

Each ``op.device`` publication carries the arm's newest tick as its cycle, and the bridge's monotonic
clock as its time, so a hold can be timed against the loss that caused it from the records.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from nasrem.errors import GdsError
from nasrem.gds.global_data_system import GlobalDataSystem
from nasrem.gds.status import Status

#: How often [s] a remote device's client repeats its value while nothing changes.
HEARTBEAT_S = 0.05
#: ``op.device``'s writer when the input device is remote (:data:`nasrem.interfaces.records.DEVICE_WRITERS`).
WRITER = "bridge"


class RemoteDevice:
    """The bridge's side of the remote input device (see the module docstring).

    ``timeout_s``: ``bridge.device_timeout_s``; ``clock``: seconds, monotonic (for the staleness rule).
    Every method may be called from any thread (Zenoh's callbacks, the bridge's loop).
    """

    def __init__(
        self,
        gds: GlobalDataSystem,
        timeout_s: float,
        log: Callable[[str], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.timeout_s = float(timeout_s)
        self.log = log
        self.clock = clock
        self.writer_of_record = gds.layout.record("op.device").writer
        self.holder: str | None = None
        self.engaged = False
        self.holds = 0  # disengagements written (for the log and tests)
        self._lock = threading.Lock()
        self._last_sample_s = 0.0
        self._client_seq: int | None = None
        self._origin: np.ndarray | None = None  # the client's offsets at the engagement
        self._arm = gds.reader("hw.sensors")
        self._arm_value = self._arm.new_value()
        # The bridge reads the run read-only; op.device is written through a handle of its own.
        self._handle: GlobalDataSystem | None = None
        self.out = None
        self._busy: str | None = None  # another bridge relays the device of this run
        if self.writer_of_record == WRITER:
            self._handle = GlobalDataSystem.attach(gds.name, gds.layout, process=WRITER)
            try:
                self.out = self._handle.writer("op.device")
            except GdsError as exc:  # a second bridge on the run: it serves everything but the device
                self._busy = str(exc)
                self._handle.close()
                self._handle = None
        if self._handle is not None and self.out is not None:
            current = self._handle.reader("op.device")
            value = current.new_value()
            if current.read(value).seq:
                self.out.value[...] = value  # go on from what an earlier bridge left (its seq, its offsets)
                if value["engaged"]:
                    self._publish(False, "a bridge starting finds the remote device engaged")
            current.close()

    @property
    def refusal(self) -> str | None:
        """Why this run takes no remote device (None: it does)."""
        if self._busy is not None:
            return f"another bridge relays this run's input device ({self._busy})"
        if self.out is None:
            return (
                f"this run's input device is not remote (op.device is written by {self.writer_of_record}): "
                "start the run with operator.input: remote"
            )
        return None

    def take(self, client: str) -> tuple[str, str]:
        """``take_device``: (``ok`` | ``rejected``, the message)."""
        if self.refusal is not None:
            return "rejected", self.refusal
        with self._lock:
            if self.holder is not None and self.holder != client:
                return "rejected", f"busy: the input device is held by {self.holder} (zenoh)"
            self.holder = client
            self._client_seq = None
            self._last_sample_s = self.clock()
        self.log(f"bridge: {client} holds the remote input device")
        return "ok", f"the input device is {client}'s"

    def release(self, client: str) -> tuple[str, str]:
        """``release_device``: the device held, and free."""
        with self._lock:
            if self.holder != client:
                return "rejected", f"{client} does not hold the input device"
            self._let_go(f"{client} released it")
        return "ok", "released: the set point holds where it is"

    def on_client_gone(self, client: str) -> None:
        """The client's liveliness token vanished: hold, and free the device."""
        with self._lock:
            if self.holder == client:
                self._let_go(f"{client} gone (its liveliness token vanished)")

    def on_sample(self, doc: dict[str, Any]) -> None:
        """A ``nasrem.device/1`` sample: written on ``op.device`` when it comes from the holder and is new."""
        offset = np.asarray(doc.get("offset"), dtype=float).reshape(-1)
        press = float(doc.get("press_n", 0.0))
        if offset.size != 6 or not np.isfinite(offset).all() or not math.isfinite(press) or press < 0:
            return  # not a device value: nothing is written
        with self._lock:
            if doc.get("client") != self.holder:
                return
            self._last_sample_s = self.clock()
            seq = int(doc.get("seq", 0))
            if not doc.get("engaged", True):
                if self.engaged:
                    self._publish(False, f"{self.holder} let go")
                return
            if self.engaged and seq == self._client_seq:
                return  # a heartbeat
            self._client_seq = seq
            v = self.out.value if self.out is not None else None
            if v is None:
                return
            if not self.engaged or self._origin is None:
                self._origin = offset  # an engagement: from zero here
            v["offset"][:] = offset - self._origin
            v["press_n"] = press
            self._publish(True, None)

    def check(self) -> None:
        """The staleness rule: an engaged device whose holder has been silent ``timeout_s`` is held."""
        with self._lock:
            if self.engaged and self.clock() - self._last_sample_s > self.timeout_s:
                self._publish(False, f"no sample of {self.holder} for {self.timeout_s:g} s")

    def close(self) -> None:
        """The bridge stops: an engaged device is held."""
        with self._lock:
            if self.engaged:
                self._let_go("the bridge stops")
            if self._handle is not None:
                self.out = None
                self._handle.close()
                self._handle = None

    # ---- with the lock held -------------------------------------------------------------------------
    def _let_go(self, why: str) -> None:
        if self.engaged:
            self._publish(False, why)
        else:
            self.log(f"bridge: the remote input device is free ({why})")
        self.holder = None
        self._client_seq = None
        self._origin = None

    def _publish(self, engaged: bool, why: str | None) -> None:
        out = self.out
        assert out is not None  # (only reached through a holder, which needs the writer)
        v = out.value
        v["seq"] = int(v["seq"]) + 1
        v["engaged"] = engaged
        if not engaged:
            v["press_n"] = 0.0
        meta = self._arm.read(self._arm_value)
        out.publish(int(meta.cycle) if meta.seq else -1, Status.OK)
        self.engaged = engaged
        if not engaged:
            self.holds += 1
            self.log(f"bridge: the remote input device is held ({why})")

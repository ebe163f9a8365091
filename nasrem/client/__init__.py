"""A Python program's handle on a run: ``nasrem.connect()`` (:mod:`nasrem.client.local`; over Zenoh,
:mod:`nasrem.bridge.remote`)."""

from nasrem.client.local import Arm, ArmState, ClientError, Command

__all__ = ["Arm", "ArmState", "ClientError", "Command"]

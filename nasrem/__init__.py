"""nasrem: the servo level of the NASREM architecture around the Servo Level World Model (NIST TN 1258).

The package is laid out by the note's columns and the machinery under them:

- :mod:`nasrem.description`: robot descriptions (YAML, URDF) and the MJCF/URDF they export,
- :mod:`nasrem.wm`: World Modeling math (kinematics, dynamics, inverses, avoidance): plain functions,
- :mod:`nasrem.gds`: the global data system in shared memory,
- :mod:`nasrem.runtime`: the cyclic node, its clocks and the supervisor,
- :mod:`nasrem.hw`, :mod:`nasrem.sp`, :mod:`nasrem.td`: the simulated arm, Sensory Processing, Task
  Decomposition processes, :mod:`nasrem.viewer`: the Rerun view.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from nasrem.errors import ConfigError, NasremError

if TYPE_CHECKING:
    from nasrem.wm.robot import Robot

__version__ = "0.1.0"
__all__ = ["ConfigError", "NasremError", "Robot", "__version__", "connect", "load_robot"]


def connect(target: str | None = None, name: str | None = None, **options: Any) -> Any:
    """A handle on a run: the only live one on this machine, ``target`` (its run id or segment), or over
    Zenoh through the run's bridge with ``"zenoh:<endpoint>"`` (e.g. ``zenoh:tcp/127.0.0.1:7447``;
    ``options``: ``run``, ``user``, ``password``). Local: :class:`nasrem.client.Arm`; remote:
    :class:`nasrem.bridge.remote.RemoteArm`, the same methods. ``name`` says who commands (in
    ``rejected: busy (held by <name>)``)."""
    if target is not None and target.startswith("zenoh:"):
        from nasrem.bridge.remote import RemoteArm

        return RemoteArm(target[len("zenoh:") :], name=name, **options)
    from nasrem.client.local import Arm, ClientError
    from nasrem.errors import GdsError

    try:
        return Arm(target, name)
    except GdsError as exc:
        raise ClientError(str(exc)) from None


def load_robot(name_or_path: str | dict[str, Any]) -> Robot:
    """Load a shipped robot by name (a folder under ``robots/``), a robot YAML, URDF or MJCF by path,
    or a ``{file, base_link, tip_link, ...}`` mapping (:mod:`nasrem.description.robot_file`)."""
    from nasrem.wm.robot import Robot

    return Robot.load(name_or_path)

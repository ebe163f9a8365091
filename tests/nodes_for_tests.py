"""Real nodes with a wrong declaration, for tests/test_ports.py (imported by the node processes)."""

from __future__ import annotations

from nasrem.config.nodes import KinematicsNodeConfig
from nasrem.runtime.ports import Ports
from nasrem.wm.nodes.kinematics_node import KinematicsNode


class KinematicsWithoutTheWrist(KinematicsNode):
    """The kinematics support with ``sp.wrist`` left out of its declaration (it still reads it)."""

    @classmethod
    def declare(cls, config: KinematicsNodeConfig) -> Ports:
        ports = KinematicsNode.declare(config)
        return Ports(
            inputs=[i for i in ports.inputs if i.record != "sp.wrist"],
            watches=ports.watches,
            outputs=ports.outputs,
            wake_on=ports.wake_on,
        )

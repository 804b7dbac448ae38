"""ROS parameters <-> the core's node-config dataclasses.

Each field of the dataclass is declared as a parameter with the dataclass default and validated once,
at start, by building the dataclass from the parameter values: a bad ``-p`` or params-file value stops
the node with the field and value named. The nodes' topology (topics, checkpoint, synchronizer, QoS) is
fixed at start, so every parameter is read-only afterwards: ``ros2 param set`` is refused with the
reason, and the node keeps running with its config. To change a setting, restart the node (or, for the
lifecycle node, clean it up and configure it again).
"""

from __future__ import annotations

import dataclasses
from typing import Generic, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ["ConfigParameters"]

C = TypeVar("C")


class ConfigParameters(Generic[C]):
    """Declares one parameter per dataclass field; ``.config`` is the validated dataclass, fixed for the run."""

    def __init__(self, node: Node, cls: type[C]) -> None:
        defaults = cls()  # type: ignore[call-arg]
        names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        # String settings are declared dynamically typed: rclpy would refuse an unquoted `off` (a YAML
        # boolean) before the dataclass could read it as the word (see from_mapping).
        node.declare_parameters("", [(name, getattr(defaults, name)) + (
            (ParameterDescriptor(dynamic_typing=True),) if isinstance(getattr(defaults, name), str) else ())
            for name in names])
        values = {name: node.get_parameter(name).value for name in names}
        self.config: C = cls.from_mapping(values, source=f"node {node.get_name()} parameters")  # type: ignore[attr-defined]
        node.add_on_set_parameters_callback(self._on_set)

    @staticmethod
    def _on_set(params: list[Parameter]) -> SetParametersResult:
        names = sorted(p.name for p in params)
        return SetParametersResult(successful=False, reason=f"parameter(s) {names} are fixed at start: restart the "
                                                             "node (or reconfigure the lifecycle node) to change them")

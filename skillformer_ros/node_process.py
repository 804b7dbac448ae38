"""The lifetime of a node's process: rclpy up, the node built and spun, then everything torn down.

:func:`run_node` is the frame every ``main`` of a node shares: Ctrl-C and an external shutdown end the
spin quietly, and whatever happens the node is destroyed and rclpy shut down.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

__all__ = ["run_node", "spin_until_shutdown"]

N = TypeVar("N", bound=Node)


def spin_until_shutdown(node: Node) -> None:
    """Spin ``node`` on one executor thread until rclpy shuts down."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.spin()


def run_node(args: Sequence[str], make_node: Callable[[], N],
             spin: Callable[[N], None] = spin_until_shutdown) -> None:
    """``rclpy.init(args=args)``, build the node with ``make_node()``, run ``spin(node)``; then destroy the
    node and shut rclpy down. Ctrl-C and an external shutdown return normally; other errors propagate
    after the clean-up."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()

"""How a plain (not lifecycle) node of the package runs as a process: ``rclpy.init``, the node
made and spun until SIGINT or SIGTERM, a configuration error told in one line with exit code 2,
and the node and context always torn down. The simulated robot and the reference controller
run this way; the calibration node has its own ``main`` (lifecycle, worker process)."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..errors import CalibrationError


def spin_node(name: str, make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run the node ``make_node`` builds until shutdown; the process's exit code (0, or 2 for a
    :class:`CalibrationError` at start, printed after ``name``)."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CalibrationError as err:
        print(f"{name}: {err}", file=sys.stderr)
        code = 2
    except RuntimeError:
        # SIGINT or SIGTERM shut the context down between a callback's check and its
        # publishing ("publisher's context is invalid"): the same clean shutdown.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code

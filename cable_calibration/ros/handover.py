"""Results from other threads (the worker's reader, the report writer) handed to the node's
executor thread."""

from __future__ import annotations

import queue
from typing import Callable

from rclpy.exceptions import InvalidHandle
from rclpy.node import Node


class Handover:
    """Items from other threads, handed to ``deliver`` on the node's executor: :meth:`put`
    queues an item and triggers a guard condition; the guard condition's callback, which the
    executor runs like any other, takes every queued item."""

    def __init__(self, node: Node, deliver: Callable):
        self._items: queue.SimpleQueue = queue.SimpleQueue()
        self._deliver = deliver
        self._guard = node.create_guard_condition(self._drain)  # the node's default callback group

    def put(self, item) -> None:
        """Any thread."""
        self._items.put(item)
        try:
            self._guard.trigger()
        except InvalidHandle:  # the node is gone: nobody to hand it to
            pass

    def _drain(self) -> None:
        # Triggers may coalesce (two puts, one callback), or come after their item was taken:
        # take whatever is there.
        while True:
            try:
                item = self._items.get_nowait()
            except queue.Empty:
                return
            self._deliver(item)

"""``cable-calibration play``: publish a bag's messages on their topics with their original
timing, for machines without ``ros2 bag play``. Messages go out as recorded (serialized
bytes), stamps untouched; with ``loop`` the bag starts over, stamps going back in time as they
do with ``ros2 bag play --loop``. With ``namespace`` (``/robot7``) each topic goes out under it
(``/robot7/joint_states``), as ``ros2 bag play`` remapped into a robot's namespace would."""

from __future__ import annotations

import time
from pathlib import Path

from ..io.bag_reader import bag_topics, read_raw
from ..io.interfaces import split_type
from ..errors import BagError


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Type`` (ImportError or AttributeError when that
    type is not installed)."""
    import importlib

    pkg, kind, name = split_type(type_name)
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def in_namespace(topic: str, namespace: str) -> str:
    """The bag's (absolute) ``topic`` under ``namespace`` ('' or '/': unchanged)."""
    namespace = namespace.strip("/")
    return f"/{namespace}{topic}" if namespace else topic


def play(
    bag: str | Path,
    *,
    rate: float = 1.0,
    loop: bool = False,
    wait: float = 0.0,
    topics: list[str] | None = None,
    namespace: str = "",
    log=print,
) -> int:
    """Publish the bag; returns the number of messages published. ``wait``: seconds to wait
    for every topic to have a subscriber before starting (0: start at once); ``namespace``:
    publish under it (see the module docstring)."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if rate <= 0:
        raise BagError(f"rate must be positive, got {rate}")
    available = bag_topics(bag)
    chosen = topics or list(available)
    missing = [t for t in chosen if t not in available]
    if missing:
        raise BagError(f"{bag}: topics {missing} are not in the bag")
    rclpy.init()
    node = rclpy.create_node("cable_calibration_player")
    count = 0
    try:
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {}
        for t in chosen:
            try:
                pubs[t] = node.create_publisher(message_class(available[t].type_name), in_namespace(t, namespace), qos)
            except (ImportError, AttributeError):
                log(f"play: skipping {t}: type {available[t].type_name} is not installed")
        deadline = time.monotonic() + wait
        while wait > 0 and time.monotonic() < deadline and not all(p.get_subscription_count() for p in pubs.values()):
            time.sleep(0.05)
        while True:
            start_wall, start_bag = time.monotonic(), None
            for topic, log_time, data in read_raw(bag, list(pubs), ordered=True):
                if start_bag is None:
                    start_bag = log_time
                delay = start_wall + (log_time - start_bag) / 1e9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                pubs[topic].publish(data)
                count += 1
            if not loop:
                break
        time.sleep(0.2)  # let the last messages leave before the publishers go
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return count

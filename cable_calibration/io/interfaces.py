"""ROS 2 message types without rclpy: the Jazzy typestore of ``rosbags`` (message classes and
CDR serialization), and what rosbag2 stores about a type, read off the installed interface
files (``share/<pkg>/msg/<Type>.msg`` and ``.json``, found by :mod:`.resources`).

The ``ros2msg`` schema text is built as rosbag2's MCAP storage builds it
(``MessageDefinitionCache``): the ``.msg`` file's text, comments included, then per dependency
a line of 80 ``=``, ``MSG: pkg/Type`` and its text. The type hash is the ``RIHS01_...`` string
rosidl generated into the type's ``.json``. The typestore is not used for either: its
``generate_msgdef`` drops the comments (other bytes than rosbag2's), and its ``hash_rihs01``
differs from rosidl's for types with ``char`` fields (5 of the 155 types installed here, e.g.
``std_msgs/msg/Char``; JointState and Imu agree, see test/test_bag.py).
"""

from __future__ import annotations

import functools
import json

from ..errors import BagError, CalibrationError
from .resources import share_path

SEPARATOR = "=" * 80
PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


@functools.cache
def typestore():
    """The ``rosbags`` typestore of ROS 2 Jazzy's message types (built once, about 0.1 s)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` (or ``pkg/Type``) into package, kind and name."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise BagError(f"not a ROS type name: {type_name!r} (expected pkg/msg/Type)")


def type_hash(type_name: str) -> str:
    """The RIHS01 type hash rosidl generated for a type (from its installed ``.json``)."""
    pkg, kind, name = split_type(type_name)
    data = json.loads(_interface_text(type_name, ".json"))
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == f"{pkg}/{kind}/{name}":
            return entry["hash_string"]
    raise BagError(f"no type hash for {type_name} in its .json description")


def _interface_text(type_name: str, suffix: str = ".msg") -> str:
    """The installed interface file of ``pkg/msg/Type`` (``.msg`` or ``.json``)."""
    pkg, kind, name = split_type(type_name)
    try:
        return share_path(f"{kind}/{name}{suffix}", pkg).read_text()
    except CalibrationError as err:
        raise BagError(f"no {suffix} file for {type_name}: {err}") from None


def _field_types(text: str, package: str) -> list[str]:
    """Non-primitive field types (``pkg/msg/Type``) used by a .msg definition. Constants
    (``TYPE NAME=value``) are always of primitive types, so they drop out too."""
    out = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVES:
            continue
        pkg, _, name = base.rpartition("/")
        out.append(f"{pkg or package}/msg/{name}")
    return out


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type: its definition, then each dependency's once."""
    main = _interface_text(type_name)
    seen: list[str] = []
    queue = _field_types(main, split_type(type_name)[0])
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        queue.extend(_field_types(_interface_text(dep), split_type(dep)[0]))
    parts = [main.rstrip("\n")]
    for dep in seen:
        dpkg, _, dname = split_type(dep)
        parts.append(f"{SEPARATOR}\nMSG: {dpkg}/{dname}\n{_interface_text(dep).rstrip()}")
    return "\n".join(parts) + "\n"

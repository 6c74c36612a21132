"""ROS 2 params files: reading one into flat dotted names (as ``--params-file`` does) and
writing flat values back in ``ros2 param dump``'s nested layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from .atomic import atomic_write

NODE_NAME = "cable_calibration"


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested maps to dotted names, as ROS does with params files."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Dotted names back to nested maps, as ``ros2 param dump`` prints them."""
    tree: dict[str, Any] = {}
    for name, value in sorted(flat.items()):
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def read_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """The flat parameters a ROS params file gives ``node_name`` (``/**`` entries first, the
    node's own entries winning). Raises :class:`ConfigError` for a file that cannot be read
    or is not a params file for that node."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ConfigError(f"cannot read params file {path}: {err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"params file {path} is not valid YAML: {err}") from err
    if not isinstance(tree, dict):
        raise ConfigError(f"params file {path} must map node names to {{ros__parameters: ...}}")
    flat: dict[str, Any] = {}
    found = False
    for key in ("/**", node_name, "/" + node_name):
        entry = tree.get(key)
        if entry is None:
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("ros__parameters"), dict):
            raise ConfigError(f"params file {path}: entry {key!r} has no ros__parameters map")
        flat.update(flatten(entry["ros__parameters"]))
        found = True
    if not found:
        raise ConfigError(f"params file {path} has no entry for node {node_name!r} (nor '/**')")
    return flat


def write_params_file(path: str | Path, flat: dict[str, Any], node_name: str = NODE_NAME, header: str = "") -> None:
    """A ROS params file for ``node_name`` holding ``flat`` (dotted names), written atomically;
    ``header`` lines become comments at the top."""
    text = yaml.safe_dump(
        {f"/{node_name}": {"ros__parameters": nest(flat)}}, sort_keys=False, default_flow_style=None, width=100
    )
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    atomic_write(path, comment + text)

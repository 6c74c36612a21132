"""The node's parameters: read-only descriptors of the settings, built from the settings
table, and the published parameters (``geometry.*``, ``calibration.*``) that only the node
itself may set."""

from __future__ import annotations

import math
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from ..errors import ConfigError
from ..io.published import PUBLISHED_PREFIXES, published_help
from ..model.sensors import SensorSet, default_sensors
from ..io.settings_table import refuse_unknown
from ..setting import Setting

CANDIDATE_HELP = (
    "An accepted estimate waiting for ~/apply, in the layouts of geometry.* and calibration.* (see docs/node.md)."
)
STATUS_HELP = "Calibration status and figures (see docs/node.md)."
PUBLISHED_CONSTRAINT = "Published by cable_calibration; set from outside is refused."
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def _is_double(value: Any) -> bool:
    return isinstance(value, float)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def setting_descriptor(setting: Setting) -> ParameterDescriptor:
    """The read-only descriptor of a setting: its description and unit, its bounds as a ROS
    range where ROS has one (double and integer scalars), and its bounds or choices in words.

    ROS ranges are inclusive and have both ends: a missing end is the type's limit, and an
    open double bound is the bound itself (the settings' validation refuses the bound, with
    the setting's name). An open integer bound is exact: ``> 1`` is ``[2, ...]``."""
    desc = ParameterDescriptor(
        description=f"{setting.description} [{setting.unit}]" if setting.unit else setting.description,
        read_only=True,
    )
    text = setting.bounds_text()
    if setting.choices is not None:
        desc.additional_constraints = f"one of: {text}"
    elif text:
        each = "each element " if isinstance(setting.default, list) else ""
        desc.additional_constraints = f"{each}{text}"
    low, high = setting.low, setting.high
    if low is None and high is None:
        return desc
    if _is_double(setting.default):
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=-sys.float_info.max if low is None else float(low),
                to_value=sys.float_info.max if high is None else float(high),
                step=0.0,
            )
        ]
    elif _is_integer(setting.default):
        lo = INT64_MIN if low is None else (math.floor(low) + 1 if setting.low_open else math.ceil(low))
        hi = INT64_MAX if high is None else (math.ceil(high) - 1 if setting.high_open else math.floor(high))
        desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return desc


def _type_words(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if _is_integer(value):
        return "an integer"
    if _is_double(value):
        return "a double (write 5.0, not 5)"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list) and value and _is_double(value[0]):
        return "a list of doubles (write 5.0, not 5)"
    if isinstance(value, list):
        return "a list of strings"
    return type(value).__name__


def _reason(err: Exception, name: str) -> str:
    return str(err).removesuffix(f": {name}")


def declare(node, name: str, default: Any, descriptor: ParameterDescriptor, bounds: str = "") -> Any:
    """Declare one parameter; a value from the command line or a params file of the wrong
    type or out of the descriptor's range is a :class:`ConfigError` naming the parameter
    (rclpy's own exceptions would end the node with a traceback)."""
    try:
        return node.declare_parameter(name, default, descriptor).value
    except InvalidParameterTypeException as err:
        raise ConfigError(f"{name} must be {_type_words(default)} ({_reason(err, name)})") from err
    except InvalidParameterValueException as err:
        raise ConfigError(f"{name} must be {bounds or 'in range'} ({_reason(err, name)})") from err


def declare_settings(node, schema) -> dict[str, Any]:
    """Declare every setting of ``schema`` read-only; returns the values the node got."""
    return {s.name: declare(node, s.name, s.default, setting_descriptor(s), s.bounds_text()) for s in schema}


def refuse_unknown_overrides(node) -> None:
    """Refuse what the params files and ``-p`` give ``node`` that is no setting, no published
    parameter and none of rclpy's own (a misspelt setting, which rclpy would ignore without a
    word and leave its default in force): a :class:`ConfigError` naming each and the nearest
    known name (:func:`~cable_calibration.io.settings_table.refuse_unknown`, as replay refuses them).
    Call it once the node has declared its parameters."""
    # rclpy keeps a node's overrides (its entries of every --params-file, matched to the node's
    # name and namespace by rcl, the -p values, the constructor's parameter_overrides) in
    # Node._parameter_overrides, where declare_parameter reads them, and has no public accessor
    # for them. Reading that protected attribute from our subclass is the least private way:
    # the public alternatives are to parse --ros-args again (rcl's matching of wildcards and
    # namespaces redone, launch's overrides missed) or automatically_declare_parameters_from_
    # overrides, which declares every name before our descriptors and publishes each.
    overrides = node._parameter_overrides
    refuse_unknown(overrides, also_known=[name for name in overrides if node.has_parameter(name)])


def published_descriptor(name: str, meanings: dict[str, str]) -> ParameterDescriptor:
    """The descriptor of published parameter ``name`` (``meanings``: :func:`published_help`)."""
    return ParameterDescriptor(
        description=meanings.get(name, CANDIDATE_HELP if name.startswith("candidate.") else STATUS_HELP),
        additional_constraints=PUBLISHED_CONSTRAINT,
    )


class PublishedParameters:
    """The parameters the node publishes from its estimate. They are declared writable (a
    read-only parameter cannot be set by the node either) and every set from outside is
    refused in the on-set callback; only the node's own :meth:`publish` goes through.
    ``sensors``: what the geometry is measured by (the meanings of its parameters)."""

    def __init__(self, node, values: dict[str, Any], sensors: SensorSet | None = None):
        self._node = node
        self._own_update = False
        meanings = published_help(default_sensors() if sensors is None else sensors)
        for name, value in values.items():
            declare(node, name, value, published_descriptor(name, meanings))
        # A params file may hold geometry.* (a ~/save output, say): the declared value is then
        # the file's, not the estimate's. What is declared counts as published; publish()
        # below sets what differs.
        self._published = {name: node.get_parameter(name).value for name in values}
        node.add_on_set_parameters_callback(self._on_set)

    def publish(self, values: dict[str, Any]) -> str | None:
        """Set the values that changed, atomically (one /parameter_events message per
        update); returns why that failed, or None."""
        changed = {k: v for k, v in values.items() if self._published.get(k) != v}
        if not changed:
            return None
        params = [Parameter(name, value=value) for name, value in changed.items()]
        # How _on_set tells this update from an outside request: set_parameters_atomically
        # runs the on-set callbacks synchronously, in this thread, before it returns, and the
        # flag is up only for the length of that call. The node publishes only from its
        # constructor (before any spinning) and from callbacks of its default callback group;
        # outside requests reach _on_set through the parameter services, whose callbacks are
        # in that same mutually exclusive group (and under the node's SingleThreadedExecutor
        # every callback runs on the one executor thread, one at a time). So no outside
        # request can be inside _on_set while the flag is up: whoever sees it up is this call.
        # (A thread-id check would not tell them apart: both now run on the executor thread.)
        self._own_update = True
        try:
            result = self._node.set_parameters_atomically(params)
        finally:
            self._own_update = False
        if not result.successful:
            return result.reason
        self._published.update(changed)
        return None

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        if self._own_update:
            return SetParametersResult(successful=True)
        for p in params:
            if p.name.startswith(PUBLISHED_PREFIXES):
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is published by {self._node.get_name()} from its estimate and cannot be set "
                    "from outside (use the ~/reset, ~/calibrate_now or ~/apply services)",
                )
        return SetParametersResult(successful=True)

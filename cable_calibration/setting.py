"""How a setting is declared: once, beside the engine field it configures.

An engine option dataclass (``RestSettings``, ``IdentificationOptions``, ...) declares each of
its user-facing fields with :func:`setting`, which keeps the default in the field and the unit,
bounds and meaning in its metadata (a :class:`Setting` without name and default).
:mod:`cable_calibration.io.settings_table` collects these declarations (and the few settings that
belong to no engine object) into the one table from which the node's parameter descriptors, the
params-file validation and the table of docs/settings.md are all derived. This module imports
nothing of ours, so every layer may use it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

SPEC_KEY = "setting"  # the metadata key of a declared field


@dataclass(frozen=True)
class Setting:
    """One setting: its dotted ``name``, ``default`` (whose type is the setting's type),
    ``unit`` ('' for none), ``description``, and what values it takes: inclusive bounds
    ``low``/``high`` (exclusive where ``low_open``/``high_open``), or ``choices``."""

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None

    def bound_error(self, value: Any) -> str | None:
        """Why a (typed) value is out of bounds or not a choice, or None if it is fine.
        Lists are checked element by element."""
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if self.choices is not None and v not in self.choices:
                return f"{self.name} must be one of {', '.join(self.choices)}, got {v!r}"
            if isinstance(v, str) or isinstance(v, bool):
                continue
            if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
                return f"{self.name} must be {self.bounds_text()}, got {v!r}"
            if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
                return f"{self.name} must be {self.bounds_text()}, got {v!r}"
        return None

    def bounds_text(self) -> str:
        """The allowed values in words: '> 0', '[0, 0.5)', 'linear, huber or cauchy', ''."""
        if self.choices is not None:
            return ", ".join(self.choices)
        if self.low is not None and self.high is not None:
            return f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {self.high:g}"
        return ""


def setting(
    default: Any,
    unit: str,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] | None = None,
    name: str | None = None,
) -> Any:
    """A dataclass field with ``default`` that is also a user-facing setting. Its metadata
    holds a :class:`Setting` whose ``name`` is the last part of the setting's name when it
    differs from the field's ('' otherwise), or its full dotted name (a class whose settings
    span sections: a sensor's), and whose default is left to the field."""
    spec = Setting(name or "", None, unit, description, low, high, low_open, high_open, choices)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata={SPEC_KEY: spec})
    return dataclasses.field(default=default, metadata={SPEC_KEY: spec})


def _full_name(spec: Setting, field: str, section: str) -> str:
    return spec.name if "." in spec.name else f"{section}.{spec.name or field}"


def declared(cls: type, section: str = "") -> list[Setting]:
    """The settings a dataclass declares, named ``section.field`` (or ``section.<spec.name>``,
    or ``spec.name`` itself where it is a full dotted name)."""
    out = []
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        if spec is None:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, tuple):
            default = list(default)
        if isinstance(default, float) and not math.isfinite(default):
            raise ValueError(f"{cls.__name__}.{f.name}: a setting's default must be finite")
        out.append(dataclasses.replace(spec, name=_full_name(spec, f.name, section), default=default))
    return out


def field_name(cls: type, setting_name: str) -> str:
    """The field of ``cls`` that the setting's last part (or its full name) names."""
    last = setting_name.rsplit(".", 1)[-1]
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        if spec is not None and (spec.name == setting_name if "." in spec.name else (spec.name or f.name) == last):
            return f.name
    raise KeyError(f"{cls.__name__} declares no setting {setting_name!r}")

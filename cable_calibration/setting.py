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
SECTION_KEY = "setting_section"  # ... and of its own section, where it is not its class's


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
    section: str | None = None,
) -> Any:
    """A dataclass field with ``default`` that is also a user-facing setting. Its metadata
    holds a :class:`Setting` whose ``name`` is the last part of the setting's name when it
    differs from the field's ('' otherwise) and whose default is left to the field;
    ``section``: the setting's section when it is not the one its class is collected under
    (the workspace's extents, ``workspace.*``, beside the home pose's ``robot.*``)."""
    spec = Setting(name or "", None, unit, description, low, high, low_open, high_open, choices)
    metadata = {SPEC_KEY: spec} if section is None else {SPEC_KEY: spec, SECTION_KEY: section}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def declared(cls: type, section: str) -> list[Setting]:
    """The settings a dataclass declares, named ``section.field`` (or ``section.<spec.name>``;
    a field declared with a section of its own is named in it)."""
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
        own = f.metadata.get(SECTION_KEY, section)
        out.append(dataclasses.replace(spec, name=f"{own}.{spec.name or f.name}", default=default))
    return out


def field_name(cls: type, setting_name: str) -> str:
    """The field of ``cls`` that the setting's last part names."""
    last = setting_name.rsplit(".", 1)[-1]
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        if spec is not None and (spec.name or f.name) == last:
            return f.name
    raise KeyError(f"{cls.__name__} declares no setting {setting_name!r}")

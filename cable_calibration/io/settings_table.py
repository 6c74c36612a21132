"""The settings table: every setting of the node and of replay, declared once.

Settings that configure an engine object are declared beside its field, with
:func:`cable_calibration.setting.setting` (default, unit, bounds, meaning), and collected
here by section; the few that belong to no engine object (the robot's name and joints, its
nominal geometry and frame convention, topics, files, diagnostics) are declared here. From
this one table come the node's parameter descriptors, the validation of params files
(:mod:`.settings`, which also builds the engine objects), the refusal of names no one knows,
and the table of docs/settings.md (``python -m cable_calibration.io.settings_table
--markdown``, checked by a test). Cable numbers in settings are 1-based, as on the robot; the
engine's indices are 0-based.
"""

from __future__ import annotations

import difflib
import sys
from typing import Any, Iterable

from ..errors import ConfigError
from ..estimation.identification import IdentificationOptions
from ..model.geometry import FrameConvention
from ..model.paper_robot import NOMINAL_BASE, NOMINAL_PLATFORM
from ..model.robot import Physics, Workspace
from ..model.sensors import KINDS
from ..online.acceptance import AcceptanceRules
from ..online.change_detection import ChangeSettings
from ..online.loop_types import Schedule
from ..online.rest_poses import RestSettings
from ..online.window import WindowSettings
from ..planning.guidance import GuidanceSettings
from ..setting import Setting, declared
from .published import GEOMETRY_NAMES, PUBLISHED_PREFIXES

__all__ = ["SCHEMA", "DEFAULTS", "BY_NAME", "SECTIONS", "markdown_table", "refuse_unknown", "unknown_names"]

_CONVENTION = FrameConvention()
_JOINTS = [f"cable_{i}" for i in range(1, 7)]

# The engine objects each section configures (several may share a section); the sensors'
# settings (noise, priors, bounds, topics ...) are declared on the sensor kinds of the table
# (model/sensors/table.py), under their full names, and join their sections below.
SECTIONS: tuple[tuple[str, type], ...] = (
    ("robot", Workspace),
    ("robot", Physics),
    ("rest", RestSettings),
    ("window", WindowSettings),
    ("identification", Schedule),
    ("identification", IdentificationOptions),
    ("acceptance", AcceptanceRules),
    ("change", ChangeSettings),
    ("guidance", GuidanceSettings),
)


def _section(name: str) -> tuple[Setting, ...]:
    """A section's settings: its engine objects', then the sensor kinds' (in the table's order).
    A class may declare a few under a full dotted name in another section than its own (the
    workspace's extents, ``workspace.*``, beside the home pose's ``robot.*``)."""
    engine = [s for section, cls in SECTIONS for s in declared(cls, section)]
    sensors = [s for kind in KINDS for s in declared(kind)]
    return tuple(s for s in engine + sensors if s.name.partition(".")[0] == name)


SCHEMA: tuple[Setting, ...] = (
    Setting(
        "robot.name", "paper_robot", "", "Name of the robot configuration; a saved state of another robot is refused."
    ),
    Setting(
        "robot.cable_joints",
        _JOINTS,
        "",
        "JointState names of cables 1..m (m >= 6), in cable order (distinct); the nominal lists below hold m or 3m "
        "values to match.",
    ),
    *_section("robot"),
    Setting(
        "robot.cable_stiffness",
        [0.0] * 6,
        "N",
        "Cable stiffness EA of cables 1..m (0 = rigid): the encoder reads the unstretched cable, l = (q + rho)(1 + "
        "T/EA), T from JointState effort, else (6 cables) the static tensions.",
        low=0.0,
    ),
    Setting(
        "nominal.base_attachments",
        NOMINAL_BASE.ravel().tolist(),
        "m",
        "Nominal a_i, x1 y1 z1 ... xm ym zm, base frame A (z up); with a pulley, where the cable meets it, on its "
        "swivel axis.",
    ),
    Setting(
        "nominal.platform_attachments",
        NOMINAL_PLATFORM.ravel().tolist(),
        "m",
        "Nominal b_i, platform (inclinometer) frame B.",
    ),
    Setting("nominal.cable_offsets", [0.0] * 6, "m", "Nominal encoder offsets rho_i (true length = reading + rho_i)."),
    Setting(
        "nominal.pulley_radii",
        [0.0] * 6,
        "m",
        "Nominal swivelling-pulley radius of cables 1..m (0 = a point anchor; all 0: the point-anchor model).",
        low=0.0,
    ),
    Setting(
        "nominal.pulley_axes",
        [0.0, 0.0, 1.0] * 6,
        "-",
        "Swivel axis of each pulley, 3m values: per cable a unit vector in frame A, the way the cable runs along it "
        "as it reaches the pulley.",
    ),
    *_section("nominal"),
    Setting(
        "convention.base_origin",
        _CONVENTION.base_origin + 1,
        "",
        "Base point at the origin of A (cable number, 1..m).",
        low=1,
    ),
    Setting(
        "convention.base_x_axis",
        _CONVENTION.base_x_axis + 1,
        "",
        "Base point that defines A's x axis (its y is 0).",
        low=1,
    ),
    Setting(
        "convention.platform_origin", _CONVENTION.platform_origin + 1, "", "Platform point at the origin of B.", low=1
    ),
    Setting(
        "convention.base_plane",
        _CONVENTION.base_plane + 1,
        "",
        "Base point in A's xy plane (its z is 0) where no sensor pins A's tilt (no inclinometer).",
        low=1,
    ),
    Setting(
        "convention.platform_x_axis",
        _CONVENTION.platform_x_axis + 1,
        "",
        "Platform point on B's x axis where no sensor pins B's rotation (no inclinometer).",
        low=1,
    ),
    Setting(
        "convention.platform_plane",
        _CONVENTION.platform_plane + 1,
        "",
        "Platform point in B's xy plane (its z is 0) where no sensor pins B's rotation about x (fewer than two "
        "inclinometers).",
        low=1,
    ),
    *_section("workspace"),
    Setting(
        "topics.joint_states",
        "joint_states",
        "",
        "sensor_msgs/JointState topic of the cable lengths (position = encoder length, m); relative names resolve in "
        "the node's namespace.",
    ),
    *_section("topics"),
    *_section("rest"),
    *_section("window"),
    *_section("noise"),
    *_section("prior"),
    *_section("identification"),
    Setting(
        "state.file",
        "",
        "",
        "State file (geometry and window) saved after each accepted update; empty: "
        "$ROS_HOME/cable_calibration/<robot.name>.state.json.",
    ),
    Setting(
        "state.params_file", "", "", "Where ~/save writes the geometry as a params file; empty: beside the state file."
    ),
    Setting(
        "state.report_dir",
        "",
        "",
        "Folder where ~/save writes the calibration report (index.html and its figures); empty: <robot.name>.report "
        "beside the params file.",
    ),
    Setting(
        "diagnostics.silent_after_s",
        2.0,
        "s",
        "A topic with no message for this long (wall time) while others arrive is reported silent.",
        low=0.0,
        low_open=True,
    ),
    *_section("acceptance"),
    Setting(
        "acceptance.auto_apply",
        True,
        "",
        "An accepted estimate replaces the published geometry at once; false: it is published as candidate.* until "
        "~/apply (or ~/reject).",
    ),
    *_section("change"),
    Setting(
        "lifecycle.autostart",
        True,
        "",
        "Configure and activate at start (ros2 run behaves as an unmanaged node); false: wait in unconfigured for a "
        "lifecycle manager.",
    ),
    Setting(
        "markers.frame_id", "cable_base", "", "TF frame of the base frame A, in which ~/markers draws the geometry."
    ),
    Setting(
        "markers.ellipsoid_scale",
        100.0,
        "",
        "The 3-sigma uncertainty ellipsoids on ~/markers are drawn this many times their size (said in the marker "
        "text).",
        low=0.0,
        low_open=True,
    ),
    *_section("guidance"),
)
DEFAULTS: dict[str, Any] = {s.name: s.default for s in SCHEMA}
# Settings with one (or three) values per cable: their length follows robot.cable_joints.
PER_CABLE: dict[str, int] = {
    "robot.cable_joints": 1,
    "robot.cable_stiffness": 1,
    "nominal.base_attachments": 3,
    "nominal.platform_attachments": 3,
    "nominal.cable_offsets": 1,
    "nominal.pulley_radii": 1,
    "nominal.pulley_axes": 3,
}
# Lists of names of any length (not one per cable: none is [""], as ROS parameters cannot be empty lists).
ANY_LENGTH: frozenset[str] = frozenset({"robot.swivel_joints"})
MIN_CABLES = 6
BY_NAME: dict[str, Setting] = {s.name: s for s in SCHEMA}
assert len(BY_NAME) == len(SCHEMA), "a setting is declared twice"
# The parameters rclpy declares on every node: a params file for the node may set them.
ROS_NODE_PARAMETERS = ("use_sim_time", "start_type_description_service")
_NEAREST_CUTOFF = 0.6  # difflib's similarity ratio below which no known name is suggested


def _nearest(name: str) -> str:
    """The known name nearest to ``name``, as words for an error message."""
    known = [*BY_NAME, *GEOMETRY_NAMES, *ROS_NODE_PARAMETERS]
    close = difflib.get_close_matches(name, known, n=1, cutoff=_NEAREST_CUTOFF)
    return f"did you mean {close[0]!r}?" if close else "no known name is near it; see the settings table"


def unknown_names(names: list[str]) -> ConfigError:
    said = ", ".join(f"{name!r} ({_nearest(name)})" for name in names)
    return ConfigError(f"unknown setting{'s' if len(names) > 1 else ''} {said}")


def refuse_unknown(names: Iterable[str], also_known: Iterable[str] = ()) -> None:
    """Refuse the names of a params file that no one knows: a misspelt setting would
    otherwise leave its default in force without a word. Known are the settings, the
    parameters the node publishes (every name under ``geometry.``, ``calibration.``,
    ``candidate.``: a result file of ``replay --output`` or ``~/save`` may serve as a params
    file; they set nothing), rclpy's own (:data:`ROS_NODE_PARAMETERS`) and ``also_known``.
    Raises :class:`ConfigError` naming each unknown name and the known name nearest to it."""
    known = {*BY_NAME, *ROS_NODE_PARAMETERS, *also_known}
    unknown = [name for name in names if name not in known and not name.startswith(PUBLISHED_PREFIXES)]
    if unknown:
        raise unknown_names(unknown)


def _default_text(setting: Setting) -> str:
    d = setting.default
    if setting.name == "nominal.base_attachments":
        return "Table 1"
    if setting.name == "nominal.platform_attachments":
        return "Table 3"
    if setting.name == "nominal.pulley_axes":
        return "6 x [0, 0, 1]"
    if isinstance(d, list):
        if d and all(x == d[0] for x in d) and len(d) > 3:
            return f"{len(d)} x {d[0]!r}"
        if d == [""]:
            return '[""]'
        if d and isinstance(d[0], str):
            return f"{d[0]} .. {d[-1]}"
        return "[" + ", ".join(f"{x:g}" for x in d) + "]"
    if isinstance(d, bool):
        return str(d).lower()
    if isinstance(d, float):
        text = f"{d:.6g}"
        return text if any(c in text for c in ".en") else text + ".0"  # a double, as YAML needs it
    if d == "":
        return '""'
    return str(d)


def markdown_table() -> str:
    """The table of settings that docs/settings.md holds, made from :data:`SCHEMA`."""
    rows = ["| name | default | unit | values | meaning |", "|---|---|---|---|---|"]
    for s in SCHEMA:
        rows.append(
            f"| `{s.name}` | {_default_text(s)} | {s.unit or '-'} | {s.bounds_text() or '-'} | {s.description} |"
        )
    return "\n".join(rows) + "\n"


if __name__ == "__main__":  # pragma: no cover - a developer's tool
    if sys.argv[1:] == ["--markdown"]:
        sys.stdout.write(markdown_table())
    else:
        sys.stderr.write("usage: python -m cable_calibration.io.settings_table --markdown\n")
        sys.exit(2)

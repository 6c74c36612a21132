"""The bundled robots: what the ``demo``, ``simulate`` and ``live`` commands know of each --
its simulated truth, params file and recording (paths in the package's share folder)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import ModuleType

from ..io.settings import Settings
from ..io.settings_table import DEFAULTS
from ..model import eight_cable_robot, paper_robot
from ..sim.sensor_world import lab_values
from ..sim.world import World

# The topics ``simulate --tracker`` and ``--mocap`` write when a params file names none.
OUTSIDE_TOPICS = {"tracker": "tracker/point", "mocap": "mocap/pose"}


@dataclass(frozen=True)
class BundledRobot:
    description: str
    module: ModuleType  # with true_geometry(convention) and, optionally, workspace()
    params_file: str
    bag: str


ROBOTS = {
    "paper": BundledRobot(
        "the paper's robot (Tables 2 and 4, offsets, gamma 0.5 deg)",
        paper_robot,
        "config/paper_robot.yaml",
        "bags/paper_robot",
    ),
    "eight_cable": BundledRobot(
        "the eight-cable pulley robot (pulleys 40 mm, cables EA 200 kN)",
        eight_cable_robot,
        "config/eight_cable_robot.yaml",
        "bags/eight_cable_robot",
    ),
}


def robot_setup(robot: str, settings: Settings):
    """The simulated truth of a bundled robot in the settings' convention, measured by the
    sensors they configure (the true values of their parameters), the world that
    measures it (None for a rigid point-anchor robot: the rigid model itself measures it, as
    always, so its recordings stay what they were), and the workspace poses are drawn from
    (the settings' home, the robot's extents). A laser tracker or motion capture stands where
    the simulated laboratory has it (:func:`~..sim.sensor_world.lab_values`)."""
    module = ROBOTS[robot].module
    truth = module.true_geometry(settings.convention(), settings.sensors())
    for sensor in truth.sensors.others:
        if lab_values(sensor) is not None:
            truth = truth.with_sensor_values(sensor.kind, lab_values(sensor))
    stiffness = settings.stiffness()
    world = World(truth, stiffness, settings.physics()) if truth.has_pulleys or stiffness is not None else None
    workspace = settings.workspace()
    if hasattr(module, "workspace"):
        workspace = replace(module.workspace(), home_depth=workspace.home_depth, home_yaw=workspace.home_yaw)
    return truth, world, workspace


def with_inclinometers(settings: Settings, count: int | None) -> Settings:
    """The settings with ``count`` inclinometers recorded (None: as they say): 0, both topics
    ""; 1, inclinometer 1 alone; 2, both (on the default topics where a topic was "")."""
    if count is None:
        return settings
    topics = ["topics.inclinometer_1", "topics.inclinometer_2"]
    values = dict(settings.values)
    for k, name in enumerate(topics):
        values[name] = "" if k >= count else (values[name] or DEFAULTS[name])
    return Settings(values)


def with_outside(settings: Settings, tracker: float | None, mocap: tuple[float, float] | None) -> Settings:
    """The settings with a laser tracker of ``tracker`` m per sample and motion capture of
    ``mocap`` (m, rad) per sample recorded (None: as they say), on their topics (the
    defaults of :data:`OUTSIDE_TOPICS` where a topic is "")."""
    values = dict(settings.values)
    if tracker is not None:
        values["topics.tracker"] = values["topics.tracker"] or OUTSIDE_TOPICS["tracker"]
        values["noise.tracker"] = float(tracker)
    if mocap is not None:
        values["topics.mocap"] = values["topics.mocap"] or OUTSIDE_TOPICS["mocap"]
        values["noise.mocap_position"], values["noise.mocap_rotation"] = (float(v) for v in mocap)
    return Settings(values)


def with_swivels(settings: Settings, noise: float | None) -> Settings:
    """The settings with swivel encoders of ``noise`` rad per sample recorded (None: as they
    say): their joints those the settings name, or ``swivel_1`` .. ``swivel_m``.
    :class:`~..errors.ConfigError` where the robot has no pulleys or the noise is not > 0."""
    if noise is None:
        return settings
    values = dict(settings.values)
    if list(values["robot.swivel_joints"]) in ([], [""]):
        values["robot.swivel_joints"] = [f"swivel_{i + 1}" for i in range(len(values["robot.cable_joints"]))]
    values["noise.swivel"] = float(noise)
    return Settings(values)

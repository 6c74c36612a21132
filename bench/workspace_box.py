"""The candidate boxes benches draw the eight-cable robot's poses from, named on the command line.

A box is ``workspace`` (the robot's configured one) or ``H/V/DEG``: the platform centroid within
+-H m of home along x and y, +-V m along z, +-DEG degrees of roll, pitch and yaw.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from cable_calibration.model.robot import Workspace


def box_spec(text: str) -> str:
    """``text`` checked as a box (an argparse ``type``): ``workspace`` or three numbers H/V/DEG."""
    if text == "workspace":
        return text
    try:
        extents = [float(v) for v in text.split("/")]
    except ValueError:
        extents = []
    if len(extents) != 3 or not all(np.isfinite(e) and e > 0.0 for e in extents):
        raise argparse.ArgumentTypeError(f"a box is 'workspace' or H/V/DEG (m, m, deg; each > 0), got {text!r}")
    return text


def box_of(robot_workspace: Workspace, text: str) -> Workspace:
    """The workspace a :func:`box_spec` names: ``robot_workspace`` itself, or its home with the extents H/V/DEG."""
    if text == "workspace":
        return robot_workspace
    horizontal, vertical, degrees = (float(v) for v in text.split("/"))
    angle = float(np.deg2rad(degrees))
    return replace(robot_workspace, horizontal=horizontal, vertical=vertical, tilt=angle, yaw=angle)

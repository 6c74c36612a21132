"""Benchmark: what box around its home pose the eight-cable robot's frame holds, to choose its ``workspace.*``.

Per candidate box ``H/V/DEG`` (the platform centroid within +-H m of home along x and y, +-V m
along z, +-DEG of roll, pitch and yaw; ``workspace`` the configured one), at the nominal
geometry and at the simulated real robot (:mod:`cable_calibration.model.eight_cable_robot`):

- tensions: whether the 64 corners of the box (every extent at +-1 together) and the share of
  ``--draws`` poses drawn uniformly in it (as plans and guidance draw) are held by some
  distribution of tensions within the limits narrowed by ``workspace.min_tension_margin``
  (1 N) on each side, at both geometries (the linear program of :mod:`cable_calibration.model.statics`);
- the platform's extent: the least clearance of the box platform's corners (its attachment
  points) to the frame's walls (the vertical planes through the outermost pulleys: the posts
  stand at their corners, so the planes are the conservative bound), to the pulleys' plane
  and to the floor (the frame's height under the pulleys);
- the cables (straight from each pulley's attachment point a_i to b_i: the 40 mm pulleys'
  wrap is ignored): the least distance between two cables, and how deep any cable enters the
  platform's box (in frame B, the box spanned by the attachment points), over the corners and
  the draws, against the same figures at the home pose.

Not checked: the winches' cable capacity, the pulleys' swivel and wrap range, the platform's
tools, anything the params file does not describe. Distances in mm, angles in degrees.
Usage: python bench/workspace_extent.py [--regions workspace 1.0/0.6/10 ...] [--draws 4000]
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace

import numpy as np

from cable_calibration.model import eight_cable_robot
from cable_calibration.model.robot import Physics, Workspace

CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))  # x, y, z, yaw, pitch, roll at +-1
MARGIN = 1.0  # N: workspace.min_tension_margin, the limits narrowed by it on each side
SEGMENT_STEPS = 200  # points along each cable where its depth inside the platform box is measured


def region(robot_workspace: Workspace, text: str) -> Workspace:
    """The box ``text`` names: ``workspace``, or H/V/DEG around the robot's home."""
    if text == "workspace":
        return robot_workspace
    horizontal, vertical, degrees = (float(v) for v in text.split("/"))
    angle = float(np.deg2rad(degrees))
    return replace(robot_workspace, horizontal=horizontal, vertical=vertical, tilt=angle, yaw=angle)


def narrowed(physics: Physics) -> Physics:
    """The physics with the tension limits :data:`MARGIN` newtons inside on each side."""
    return replace(physics, tension_min=physics.tension_min + MARGIN, tension_max=physics.tension_max - MARGIN)


def wall_clearance(geometry, position, rotation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pose, the least distance (m) of the platform's points to the frame's side walls,
    to the pulleys' plane (above) and to the floor (the frame's height under the pulleys)."""
    points = np.einsum("nij,kj->nki", rotation, geometry.platform) + position[:, None, :]
    low, high = geometry.base[:, :2].min(axis=0), geometry.base[:, :2].max(axis=0)
    side = np.minimum(points[..., :2] - low, high - points[..., :2]).min(axis=(1, 2))
    top = geometry.base[:, 2].max()
    above = (top - points[..., 2]).min(axis=1)
    floor = (points[..., 2] - (top - eight_cable_robot.HEIGHT)).min(axis=1)
    return side, above, floor


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """The least distance (N,) between segments p0-p1 and q0-q1 ((N, 3) each), by the
    closest points of the two lines clamped to the segments (sampled along one, exact enough
    for a clearance of millimetres over metres of cable)."""
    t = np.linspace(0.0, 1.0, SEGMENT_STEPS)[None, :, None]
    along = p0[:, None, :] + t * (p1 - p0)[:, None, :]  # (N, T, 3) points on the first cable
    d = (q1 - q0)[:, None, :]
    s = np.clip(np.sum((along - q0[:, None, :]) * d, axis=2) / np.sum(d * d, axis=2), 0.0, 1.0)
    nearest = q0[:, None, :] + s[..., None] * d
    return np.linalg.norm(along - nearest, axis=2).min(axis=1)


def cable_clearances(geometry, position, rotation) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the least distance (m) between two cables, and the deepest any cable runs
    inside the platform's box (m; 0 outside), the cable's last 1 % at its attachment left out."""
    ends = np.einsum("nij,kj->nki", rotation, geometry.platform) + position[:, None, :]
    m = geometry.n_cables
    between = np.full(len(position), np.inf)
    for i, j in itertools.combinations(range(m), 2):
        a_i, a_j = (
            np.broadcast_to(geometry.base[i], ends[:, i].shape),
            np.broadcast_to(geometry.base[j], ends[:, j].shape),
        )
        between = np.minimum(between, segment_distance(a_i, ends[:, i], a_j, ends[:, j]))
    low, high = geometry.platform.min(axis=0), geometry.platform.max(axis=0)
    t = np.linspace(0.0, 0.99, SEGMENT_STEPS)[None, :, None]
    depth = np.zeros(len(position))
    for i in range(m):
        # The cable's points in frame B: R^T (a_i + t (b_i - a_i) - p).
        along = geometry.base[i] + t * (ends[:, i] - geometry.base[i])[:, None, :] - position[:, None, :]
        in_b = np.einsum("nji,ntj->nti", rotation, along)
        inside = np.minimum(in_b - low, high - in_b).min(axis=2)  # > 0: inside the box by this much
        depth = np.maximum(depth, np.maximum(inside, 0.0).max(axis=1))
    return between, depth


def report(name: str, workspace: Workspace, draws: int) -> None:
    nominal, truth = eight_cable_robot.nominal_geometry(), eight_cable_robot.true_geometry()
    physics = narrowed(eight_cable_robot.physics())
    rng = np.random.default_rng(1)
    corners = workspace.at(nominal, CORNERS)
    drawn = workspace.draw(nominal, draws, rng)
    held_corners = physics.feasible(nominal, *corners) & physics.feasible(truth, *corners)
    held_drawn = physics.feasible(nominal, *drawn) & physics.feasible(truth, *drawn)
    poses = tuple(np.concatenate([c, d]) for c, d in zip(corners, drawn))
    side, above, floor = wall_clearance(nominal, *poses)
    between, depth = cable_clearances(nominal, *poses)
    h, v = workspace.horizontal, workspace.vertical
    print(
        f"{name:13s} +-{h:.2f}/{v:.2f} m +-{np.rad2deg(workspace.tilt):4.1f}/{np.rad2deg(workspace.yaw):4.1f} deg: "
        f"corners held {int(held_corners.sum()):2d}/64, drawn held {held_drawn.mean():6.1%}; "
        f"clearance mm walls {side.min() * 1e3:5.0f} top {above.min() * 1e3:5.0f} floor {floor.min() * 1e3:5.0f}; "
        f"cables apart >= {between.min() * 1e3:5.1f} mm, inside platform <= {depth.max() * 1e3:5.1f} mm "
        f"(corners {int(np.sum(depth[:64] > 0)):2d}/64, drawn {np.mean(depth[64:] > 0):5.1%})",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--regions", nargs="+", default=["workspace", "1.0/0.6/10", "1.0/0.6/20"])
    parser.add_argument("--draws", type=int, default=4000, help="poses drawn uniformly per region")
    args = parser.parse_args()
    robot_workspace = eight_cable_robot.workspace()
    home = robot_workspace.at(eight_cable_robot.nominal_geometry(), np.zeros((1, 6)))
    between, depth = cable_clearances(eight_cable_robot.nominal_geometry(), *home)
    print(f"home: cables apart >= {between.min() * 1e3:.1f} mm, inside the platform <= {depth.max() * 1e3:.1f} mm")
    for text in args.regions:
        report(text, region(robot_workspace, text), args.draws)


if __name__ == "__main__":
    main()

"""Benchmark: what box around its home pose the eight-cable robot's frame holds, to choose its ``workspace.*``.

Per candidate box ``H/V/DEG`` (the platform centroid within +-H m of home along x and y, +-V m
along z, +-DEG of roll, pitch and yaw; ``workspace`` the one ``--params-file`` configures), for
the robot of :mod:`cable_calibration.model.eight_cable_robot` (its nominal geometry, its simulated
real one, its physics):

- tensions, at the nominal AND the real geometry: whether the 64 corners of the box (every
  extent at +-1 together) and the share of ``--draws`` poses drawn uniformly in it (as plans and
  guidance draw) are held by some distribution of tensions within the limits narrowed by the
  params file's ``workspace.min_tension_margin`` on each side (the linear program of
  :mod:`cable_calibration.model.statics`);
- the platform's extent, at the nominal geometry only: the least clearance of the platform's
  corners (its attachment points) to the frame's walls (the vertical planes through the
  outermost pulleys: the posts stand at their corners, so the planes are the conservative
  bound), to the pulleys' plane and to the floor (the frame's height under the pulleys);
- the cables (straight from each pulley's attachment point a_i to b_i: the 40 mm pulleys' wrap
  is ignored): how deep any cable enters the platform's box (in frame B, the box spanned by the
  attachment points), over the corners and the draws, with no margin, at the nominal geometry
  (the column that sets the box) and, beside it, at the real one. The box of the attachment
  points is a proxy for the platform's body, and the real robot's points lie up to 40 mm from
  the nominal's, so the nominal's figure is a guide, not a guarantee.

Not checked: cable against cable (cables 1-7, 2-4, 3-5 and 6-8 intersect at home: the design's
crossing), the winches' cable capacity, the pulleys' swivel and wrap range, the platform's tools.
Distances in mm, angles in degrees.
Usage: python bench/workspace_extent.py [--regions workspace 1.0/0.6/10 ...] [--draws 4000] [--params-file PATH]
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np

from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.robot import Physics, Workspace
from workspace_box import box_of, box_spec

CORNERS = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))  # x, y, z, yaw, pitch, roll at +-1
PARAMS_FILE = Path(__file__).resolve().parents[1] / "config" / "eight_cable_robot.yaml"
SEGMENT_STEPS = 200  # points along each cable where its depth inside the platform box is measured


def narrowed(physics: Physics, margin: float) -> Physics:
    """The physics with the tension limits ``margin`` newtons inside on each side."""
    return replace(physics, tension_min=physics.tension_min + margin, tension_max=physics.tension_max - margin)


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


def platform_depth(geometry, position, rotation) -> np.ndarray:
    """Per pose, the deepest (m; 0 outside) any cable runs inside the platform's box (the box its
    attachment points span in frame B), the cable's last 1 % at its attachment left out."""
    ends = np.einsum("nij,kj->nki", rotation, geometry.platform) + position[:, None, :]
    low, high = geometry.platform.min(axis=0), geometry.platform.max(axis=0)
    t = np.linspace(0.0, 0.99, SEGMENT_STEPS)[None, :, None]
    depth = np.zeros(len(position))
    for i in range(geometry.n_cables):
        # The cable's points in frame B: R^T (a_i + t (b_i - a_i) - p).
        along = geometry.base[i] + t * (ends[:, i] - geometry.base[i])[:, None, :] - position[:, None, :]
        in_b = np.einsum("nji,ntj->nti", rotation, along)
        inside = np.minimum(in_b - low, high - in_b).min(axis=2)  # > 0: inside the box by this much
        depth = np.maximum(depth, np.maximum(inside, 0.0).max(axis=1))
    return depth


def depth_text(depth: np.ndarray) -> str:
    """The deepest entry (mm) over the 64 corners and the draws after them, and how many enter."""
    entering = f"corners {int(np.sum(depth[:64] > 0)):2d}/64, drawn {np.mean(depth[64:] > 0):5.1%}"
    return f"<= {depth.max() * 1e3:5.1f} mm ({entering})"


def report(name: str, workspace: Workspace, draws: int) -> None:
    nominal, truth = eight_cable_robot.nominal_geometry(), eight_cable_robot.true_geometry()
    physics = narrowed(eight_cable_robot.physics(), workspace.min_tension_margin)
    rng = np.random.default_rng(1)
    corners = workspace.at(nominal, CORNERS)
    drawn = workspace.draw(nominal, draws, rng)
    held_corners = physics.feasible(nominal, *corners) & physics.feasible(truth, *corners)
    held_drawn = physics.feasible(nominal, *drawn) & physics.feasible(truth, *drawn)
    poses = tuple(np.concatenate([c, d]) for c, d in zip(corners, drawn))
    side, above, floor = wall_clearance(nominal, *poses)
    h, v = workspace.horizontal, workspace.vertical
    print(
        f"{name:13s} +-{h:.2f}/{v:.2f} m +-{np.rad2deg(workspace.tilt):4.1f}/{np.rad2deg(workspace.yaw):4.1f} deg: "
        f"corners held {int(held_corners.sum()):2d}/64, drawn held {held_drawn.mean():6.1%}; "
        f"clearance mm walls {side.min() * 1e3:5.0f} top {above.min() * 1e3:5.0f} floor {floor.min() * 1e3:5.0f}; "
        f"cable inside platform, nominal {depth_text(platform_depth(nominal, *poses))}, "
        f"real {depth_text(platform_depth(truth, *poses))}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--regions", nargs="+", type=box_spec, default=["workspace", "1.0/0.6/10", "1.0/0.6/20"])
    parser.add_argument("--draws", type=int, default=4000, help="poses drawn uniformly per region")
    parser.add_argument("--params-file", type=Path, default=PARAMS_FILE, help="its workspace.* (box and margin)")
    args = parser.parse_args()
    robot_workspace = Settings.from_file(args.params_file).workspace()
    for text in args.regions:
        report(text, box_of(robot_workspace, text), args.draws)


if __name__ == "__main__":
    main()

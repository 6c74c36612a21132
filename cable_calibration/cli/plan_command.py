"""``cable-calibration plan``: a calibration campaign of N rest poses, planned before the robot
moves (:mod:`cable_calibration.planning.campaign`), written as PLAN.yaml
(:mod:`cable_calibration.io.plan_file`), and the table of the plan against N random poses and
the condition-number design."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..io.plan_file import plan_tree, write_plan
from ..io.settings import Settings
from ..planning.campaign import Campaign, CampaignRequest, plan_campaign
from ..planning.selection import CRITERIA
from ..report.result import read_result


def add_plan(sub) -> None:
    plan = sub.add_parser("plan", help="plan a calibration campaign: N feasible rest poses chosen for the criterion")
    plan.add_argument("--params-file", required=True, help="ROS params file of the robot (its settings)")
    plan.add_argument(
        "--result", help="plan at this result's geometry (replay --output, ~/save) instead of the nominal"
    )
    plan.add_argument("--poses", type=int, required=True, help="rest poses in the campaign")
    plan.add_argument("--out", required=True, help="the plan file to write (PLAN.yaml)")
    plan.add_argument("--criterion", choices=CRITERIA, default="i_optimal", help="what the plan optimizes")
    plan.add_argument("--candidates", type=int, default=2000, help="random feasible poses to choose from (2000)")
    plan.add_argument(
        "--robust", type=int, default=4, help="geometries the plan is made for: the planning one and drawn ones (4)"
    )
    plan.add_argument(
        "--spread", type=float, default=0.4, help="the drawn geometries' offsets, in prior standard deviations (0.4)"
    )
    plan.add_argument(
        "--samples", type=float, default=100.0, help="sensor samples averaged per rest pose: a dwell's noise (100)"
    )
    plan.add_argument("--seed", type=int, default=1, help="random seed (1)")
    plan.set_defaults(func=run_plan)


def run_plan(args: argparse.Namespace) -> int:
    settings = Settings.from_file(args.params_file)
    geometry, planned_at = settings.nominal(), "nominal"
    if args.result:
        geometry, planned_at = read_result(args.result).geometry, str(args.result)
    prior = settings.identification_options().prior
    prior_sigma = prior.sigma if prior is not None else np.full(geometry.layout.n_params, np.inf)
    request = CampaignRequest(
        geometry,
        prior_sigma,
        settings.sensors().sample_sigmas / np.sqrt(args.samples),
        args.poses,
        settings.convention(),
        settings.workspace(),
        settings.physics(),
        pool=args.candidates,
        criterion=args.criterion,
        robust=args.robust,
        spread=args.spread,
    )
    t0 = time.perf_counter()
    campaign = plan_campaign(request, np.random.default_rng(args.seed))
    seconds = time.perf_counter() - t0
    about = {
        "robot": settings["robot.name"],
        "frame": settings["markers.frame_id"],
        "planned_at": planned_at,
        "criterion": args.criterion,
        "ensemble": {"geometries": args.robust, "spread": args.spread, "candidates": args.candidates},
    }
    write_plan(args.out, plan_tree(campaign, geometry.layout.names, about))
    print(
        f"{args.poses} rest poses for {settings['robot.name']} planned at the {planned_at} geometry ({args.criterion}; "
        f"for {args.robust} geometries at {args.spread:g} prior standard deviations; {args.candidates} candidates; "
        f"{seconds:.1f} s)"
    )
    print(design_table(campaign, args.poses))
    print(
        f"tour from home: {args.poses} moves, {campaign.travel:.2f} m of the largest cable's travel; written {args.out}"
    )
    return 0


def design_table(campaign: Campaign, n: int) -> str:
    """The designs compared, each by both criteria: the predicted RMS position (mm) and
    rotation (deg) errors over the workspace and their combination, the information's
    log-determinant, at the planning geometry, and the worst position error over the ensemble."""
    names = {"plan": "the plan", "random": f"{n} random poses", "condition": "condition-number design"}
    rows = [
        f"{'design':<26}{'position mm':>12}{'rotation deg':>14}{'combined mm':>13}{'log det':>10}"
        f"{'worst position mm':>19}"
    ]
    for d in campaign.designs:
        e = d.at_geometry
        rows.append(
            f"{names[d.name]:<26}{e.position * 1e3:>12.4f}{np.rad2deg(e.rotation):>14.5f}{e.combined * 1e3:>13.4f}"
            f"{e.log_det:>10.1f}{d.worst.position * 1e3:>19.4f}"
        )
    return "\n".join(rows)

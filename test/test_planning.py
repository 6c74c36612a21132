"""Where the robot should go: the criterion against the direct kinematics, the plan and the
suggestions feasible on both bundled robots, the plan file's layout, a plan against random
poses, and a far anchor poorly seen."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cable_calibration.cli.main import main
from cable_calibration.estimation.identification import identify
from cable_calibration.estimation.observability import information_factors
from cable_calibration.io.plan_file import read_plan
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.kinematics import cable_tensions, direct_kinematics, encoder_readings, hangs_below_base
from cable_calibration.model.rotations import log_so3
from cable_calibration.model.workspace_poses import sample_poses
from cable_calibration.planning.campaign import CampaignRequest, design, plan_campaign
from cable_calibration.planning.criterion import pose_error_model, pose_sensitivities, predicted_error
from cable_calibration.planning.criterion import prior_information
from cable_calibration.planning.guidance import GuidanceJob, GuidanceSettings, suggest
from cable_calibration.planning.tour import tour, tour_length
from cable_calibration.sim.accuracy import pose_accuracy
from cable_calibration.sim.simulation import measure
from cable_calibration.sim.world import World

from ros_helpers import ROOT

ROBOTS = {"paper": ("paper_robot.yaml", paper_robot), "eight_cable": ("eight_cable_robot.yaml", eight_cable_robot)}


def _robot(name):
    config, module = ROBOTS[name]
    settings = Settings.from_file(ROOT / "config" / config)
    return settings, module.true_geometry(settings.convention())


def _request(settings, n, **kw):
    nominal = settings.nominal()
    sigmas = settings.sensors().sample_sigmas / np.sqrt(100)
    prior = settings.identification_options().prior.sigma
    return CampaignRequest(
        nominal, prior, sigmas, n, settings.convention(), settings.workspace(), settings.physics(), **kw
    )


def _inside_workspace(settings, geometry, position, rotation) -> bool:
    """Every pose's platform centroid within the workspace's box around home, its tilt and yaw
    within their extents (and a hair of round-off)."""
    ws = settings.workspace()
    home_p, home_r = ws.home(geometry)
    centroid = geometry.platform.mean(axis=0)
    offset = position + rotation @ centroid - (home_p + home_r @ centroid)
    yaw, pitch, roll = Rotation.from_matrix(rotation).as_euler("ZYX").T
    turn = np.angle(np.exp(1j * (yaw - ws.home_yaw)))
    tol = 1e-9
    return bool(
        np.all(np.abs(offset[:, :2]) <= ws.horizontal + tol)
        and np.all(np.abs(offset[:, 2]) <= ws.vertical + tol)
        and np.all(np.abs(pitch) <= ws.tilt + tol)
        and np.all(np.abs(roll) <= ws.tilt + tol)
        and np.all(np.abs(turn) <= ws.yaw + tol)
    )


def _feasible(settings, geometry, position, rotation) -> bool:
    physics = settings.physics()
    held = physics.feasible(geometry, position, rotation).all()
    return bool(held and hangs_below_base(geometry, position, rotation).all())


@pytest.mark.parametrize("name", ["paper", "eight_cable"])
def test_the_criterion_is_the_direct_kinematics_to_first_order(name):
    """A small geometry error moves the pose the direct kinematics finds from the true
    readings as the sensitivities say (least squares for eight cables)."""
    settings, truth = _robot(name)
    rng = np.random.default_rng(3)
    position, rotation = sample_poses(truth, 5, rng, settings.workspace(), settings.physics())
    free = settings.convention().free(truth.layout)
    step = np.zeros(truth.layout.n_params)
    step[free] = rng.normal(0.0, 1e-6, len(free))
    model = truth.with_vector(truth.to_vector() + step)
    found = direct_kinematics(model, encoder_readings(truth, position, rotation), position, rotation, tol=1e-13)
    assert found.converged.all()
    moved = np.hstack(
        [found.position - position, log_so3(np.einsum("nij,nkj->nik", found.rotation, rotation))]
    )  # (dp, dw), dw in frame A
    predicted = -pose_sensitivities(truth, position, rotation, free) @ step[free]
    np.testing.assert_allclose(moved, predicted, atol=1e-3 * np.abs(predicted).max())


@pytest.mark.parametrize("name", ["paper", "eight_cable"])
def test_every_planned_pose_is_feasible_in_the_workspace(name):
    settings, _ = _robot(name)
    # 20 poses: at 12 the greedy plan of the paper's robot beat random poses on 4 of 5 seeds without the tension
    # margin and 3 of 5 with it; at 20 on every one, by 3 to 5 times.
    campaign = plan_campaign(_request(settings, 20, pool=300), np.random.default_rng(0))
    nominal = settings.nominal()
    assert len(campaign.position) == 20
    assert _feasible(settings, nominal, campaign.position, campaign.rotation)
    assert _inside_workspace(settings, nominal, campaign.position, campaign.rotation)
    names = [d.name for d in campaign.designs]
    assert names == ["plan", "random", "condition"]
    plan, random = campaign.designs[0], campaign.designs[1]
    assert plan.at_geometry.combined < random.at_geometry.combined  # what it was chosen for
    assert plan.worst.combined >= plan.at_geometry.combined - 1e-15


def test_a_plan_at_the_nominal_is_held_by_the_real_robot():
    """The paper's robot is 10 cm off its nominal (b4.z: two prior standard deviations): the
    tension margin keeps (nearly) every pose planned at the nominal holdable at the true
    geometry; the few drawn geometries alone (no margin) leave a quarter unholdable."""
    settings, truth = _robot("paper")
    request = _request(settings, 20, pool=300)
    assert request.workspace.tension_margin > 0  # the bundled file's, the default
    physics = settings.physics()
    unheld = []
    for margin, floor in ((request.workspace.tension_margin, request.workspace.min_tension_margin), (0.0, 0.0)):
        workspace = replace(request.workspace, tension_margin=margin, min_tension_margin=floor)
        made = design(replace(request, workspace=workspace), np.random.default_rng(0))
        unheld.append(int((~physics.feasible(truth, made.position[made.chosen], made.rotation[made.chosen])).sum()))
    assert unheld[0] <= 1 and unheld[1] >= 4, unheld


def test_suggestions_before_a_calibration_are_held_by_the_real_robot():
    """The same rule on-line: before any rest pose the uncertainty is the prior's, and the
    suggestions at the nominal are holdable by the real robot, 10 cm off."""
    settings, truth = _robot("paper")
    nominal = settings.nominal()
    none = np.zeros((0, 3)), np.zeros((0, 3, 3))
    for seed in range(2):
        s = suggest(_job(settings, nominal, *none, GuidanceSettings(count=5, candidates=150), seed=seed))
        assert _feasible(settings, truth, s.position, s.rotation)


@pytest.mark.parametrize("name", ["paper", "eight_cable"])
def test_every_suggested_pose_is_feasible_in_the_workspace(name):
    settings, truth = _robot(name)
    rng = np.random.default_rng(1)
    nominal = settings.nominal()
    position, rotation = sample_poses(nominal, 30, rng, settings.workspace(), settings.physics())
    job = _job(settings, nominal, position, rotation, GuidanceSettings(count=4, candidates=150))
    s = suggest(job)
    assert len(s.position) == 4
    assert _feasible(settings, nominal, s.position, s.rotation)
    assert _inside_workspace(settings, nominal, s.position, s.rotation)
    assert 0.0 < s.gain < 1.0 and s.predicted.position > 0 and s.predicted.rotation > 0
    assert _feasible(settings, truth, s.position, s.rotation) or name == "paper"  # the nominal is 10 cm off


def test_suggestions_are_held_by_the_real_robot_with_a_geometry_a_few_sd_off():
    """Issue 17: the suggestions at a geometry the real robot's is a few of its standard
    deviations off are holdable by the real robot: calibrated (the window's covariance, the
    tensions' deviations millinewtons), each static tension keeps the floor of
    workspace.min_tension_margin newtons inside the limits; with the nominal among 20 poses it
    was not fitted on (the window's covariance is not the nominal's: centimetres off), the
    margin is the prior's."""
    settings, truth = _robot("paper")
    physics, guidance = settings.physics(), GuidanceSettings(count=5, candidates=150)
    floor = settings.workspace().min_tension_margin
    assert floor > 0  # the bundled file's, the default
    com = np.asarray(physics.center_of_mass)
    for seed in range(2):
        rng = np.random.default_rng(seed)
        position, rotation = sample_poses(truth, 40, rng, settings.workspace(), physics)
        at_truth = _job(settings, truth, position, rotation, guidance, seed=seed)
        covariance = np.linalg.inv(
            prior_information(at_truth.prior_sigma) + np.einsum("nki,nkj->ij", *[at_truth.factors] * 2)
        )
        values, vectors = np.linalg.eigh(covariance)
        vector = truth.to_vector()
        vector[at_truth.free] += 3.0 * (vectors * np.sqrt(np.maximum(values, 0.0))) @ rng.normal(size=len(values))
        off = truth.with_vector(vector)
        s = suggest(_job(settings, off, position, rotation, guidance, seed=seed))
        assert _feasible(settings, truth, s.position, s.rotation)
        tensions = cable_tensions(off, s.position, s.rotation, mass=physics.mass, center_of_mass=com)
        assert np.all(tensions >= physics.tension_min + floor - 1e-9) and np.all(
            tensions <= physics.tension_max - floor
        )
        nominal = settings.nominal()
        job = replace(_job(settings, nominal, position[:20], rotation[:20], guidance, seed=seed), fitted=False)
        s = suggest(job)
        assert _feasible(settings, truth, s.position, s.rotation)


def _job(settings, geometry, position, rotation, guidance=GuidanceSettings(), emphasis=None, seed=0):
    free = settings.convention().free(geometry.layout)
    sigmas = settings.sensors().sample_sigmas / np.sqrt(100)
    factors = information_factors(geometry, position, rotation, sigmas)[:, :, free]
    prior = settings.identification_options().prior.sigma[free]
    physics, workspace = settings.physics(), settings.workspace()
    return GuidanceJob(geometry, free, factors, prior, sigmas, workspace, physics, guidance, seed, emphasis)


def test_the_plan_file_layout(tmp_path):
    out = tmp_path / "PLAN.yaml"
    code = main(
        ["plan", "--params-file", str(ROOT / "config" / "paper_robot.yaml"), "--poses", "8", "--out", str(out)]
        + ["--candidates", "200", "--robust", "2"]
    )
    assert code == 0
    tree = yaml.safe_load(out.read_text())
    assert {"robot", "frame", "planned_at", "criterion", "poses", "predicted", "compared", "ensemble"} <= set(tree)
    assert tree["robot"] == "paper_robot" and tree["frame"] == "cable_base" and tree["planned_at"] == "nominal"
    assert len(tree["poses"]) == 8 and all(set(p) == {"position", "orientation"} for p in tree["poses"])
    quaternions = np.array([p["orientation"] for p in tree["poses"]])
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-12)
    assert np.all(quaternions[:, 3] >= 0)
    predicted = tree["predicted"]
    assert predicted["position_error"] > 0 and predicted["rotation_error"] > 0 and len(predicted["std"]) == 40
    assert "a1.x" not in predicted["std"] and "a3.y" not in predicted["std"]  # the gauge is fixed
    assert [c["design"] for c in tree["compared"]] == ["random", "condition"]
    position, rotation = read_plan(out)
    settings = Settings.from_file(ROOT / "config" / "paper_robot.yaml")
    assert _feasible(settings, settings.nominal(), position, rotation)


def test_a_plan_at_a_results_geometry(tmp_path):
    """--result plans at the result's geometry (a result file is the published parameters)."""
    from cable_calibration.io.params_files import write_params_file
    from cable_calibration.io.published import published_values
    from cable_calibration.online.loop_types import CalibrationState

    truth = paper_robot.true_geometry()
    result = tmp_path / "result.yaml"
    write_params_file(result, published_values(CalibrationState(truth, np.zeros(47), status="calibrated")))
    out = tmp_path / "plan.yaml"
    args = ["plan", "--params-file", str(ROOT / "config" / "paper_robot.yaml"), "--result", str(result)]
    assert main(args + ["--poses", "6", "--out", str(out), "--candidates", "150", "--robust", "1"]) == 0
    tree = yaml.safe_load(out.read_text())
    assert tree["planned_at"] == str(result)
    position, rotation = read_plan(out)
    settings = Settings.from_file(ROOT / "config" / "paper_robot.yaml")
    assert _feasible(settings, truth, position, rotation)


def test_the_tour_is_shorter_than_the_order_chosen():
    settings, _ = _robot("paper")
    made = design(_request(settings, 20, pool=300, robust=1), np.random.default_rng(2))
    nominal = settings.nominal()
    readings = encoder_readings(nominal, made.position[made.chosen], made.rotation[made.chosen])
    home = encoder_readings(nominal, *settings.workspace().home(nominal))[0]
    order = tour(readings, home)
    assert sorted(order) == list(range(20))
    assert tour_length(readings[order], home) < tour_length(readings, home)


def _first_reaching(obs, settings, truth, world, test, target, start, stop):
    """The first pose count from ``start`` whose fit of the first poses of ``obs`` leaves an
    RMS position error at or below ``target`` on the ``test`` poses (None: not by ``stop``)."""
    nominal, options = settings.nominal(), settings.identification_options()
    home, geometry = settings.workspace().home(nominal), nominal
    for n in range(start, stop + 1):
        result = identify(obs.subset(np.arange(n)), geometry, home=home, options=options)
        if result.success:
            geometry = result.geometry
        if pose_accuracy(result.geometry, truth, *test, world=world).position_rms <= target:
            return n
    return None


def test_a_plan_reaches_an_accuracy_with_fewer_poses_than_random_poses():
    """The paper's robot, from its nominal, dwell-level noise, measured by the simulator's
    world: a plan reaches 0.1 mm (the issue's target) on fresh poses with fewer poses than random poses
    on at least 4 of 5 seeds."""
    settings, truth = _robot("paper")
    physics, workspace, noise = settings.physics(), settings.workspace(), settings.noise()
    world = World(truth, None, physics)
    wins = []
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        test = sample_poses(truth, 150, rng, workspace, physics)
        made = design(_request(settings, 40, pool=500, robust=2), rng)
        keep = physics.feasible(truth, made.position[made.chosen], made.rotation[made.chosen])
        planned = [x[made.chosen][keep] for x in (made.position, made.rotation)]
        random = sample_poses(truth, 40, rng, workspace, physics)
        counts = []
        for position, rotation in (planned, random):
            obs = measure(truth, position, rotation, rng, noise, samples=100, world=world)
            counts.append(_first_reaching(obs, settings, truth, world, test, 0.1e-3, 18, len(obs)))
        plan, rand = (c if c is not None else np.inf for c in counts)
        wins.append(plan < rand)
    assert sum(wins) >= 4, wins


def test_a_far_anchor_poorly_seen_gets_suggestions_that_show_it():
    """A robot that has rested only in one corner of its workspace (near anchors 1 and 2)
    knows its far anchors (5 and 6) least: the first suggestion lies toward them and lowers
    their uncertainty more than the typical candidate does."""
    settings, _ = _robot("paper")
    nominal = settings.nominal()
    ws, physics = settings.workspace(), settings.physics()
    position, rotation = sample_poses(nominal, 2000, np.random.default_rng(4), ws, physics)
    home_p, home_r = ws.home(nominal)
    centroid = position + rotation @ nominal.platform.mean(axis=0)
    home_c = home_p + home_r @ nominal.platform.mean(axis=0)
    corner = (centroid[:, 0] < home_c[0] - 0.05) & (centroid[:, 1] < home_c[1] - 0.05)
    window = np.flatnonzero(corner)[:40]
    job = _job(settings, nominal, position[window], rotation[window], GuidanceSettings(count=3, candidates=300))
    s = suggest(job)
    far = nominal.base[4:].mean(axis=0)  # anchors 5 and 6 (one point in the paper's 3-3 design)
    suggested = s.position[0] + s.rotation[0] @ nominal.platform.mean(axis=0)
    seen = centroid[window].mean(axis=0)
    assert np.linalg.norm((suggested - far)[:2]) < np.linalg.norm((seen - far)[:2]) - 0.05
    # Its information on the far anchors' coordinates, against the median candidate's.
    free = list(job.free)
    lay = nominal.layout
    far_params = [free.index(i) for i in range(lay.base.start + 12, lay.base.start + 18)]
    before = np.linalg.inv(prior_information(job.prior_sigma) + np.einsum("nki,nkj->ij", job.factors, job.factors))

    def drop(f):
        after = np.linalg.inv(np.linalg.inv(before) + f.T @ f)
        return np.trace(before[np.ix_(far_params, far_params)]) - np.trace(after[np.ix_(far_params, far_params)])

    f_first = information_factors(nominal, s.position[:1], s.rotation[:1], job.sigmas)[0][:, job.free]
    pool = sample_poses(nominal, 100, np.random.default_rng(5), ws, physics)
    f_pool = information_factors(nominal, *pool, job.sigmas)[:, :, job.free]
    assert drop(f_first) > np.median([drop(f) for f in f_pool])


def test_predicted_error_is_the_mean_pose_variance():
    """V = tr(M C): the mean over the samples of each pose's variance A C A^T."""
    settings, truth = _robot("paper")
    free = settings.convention().free(truth.layout)
    rng = np.random.default_rng(8)
    position, rotation = sample_poses(truth, 20, rng, settings.workspace(), settings.physics())
    model = pose_error_model(truth, position, rotation, free)
    a = rng.normal(size=(len(free), len(free)))
    information = a @ a.T + np.eye(len(free))
    c = np.linalg.inv(information)
    sens = pose_sensitivities(truth, position, rotation, free)
    per_pose = np.einsum("nki,ij,nkj->nk", sens, c, sens)
    e = predicted_error(model, information)
    assert e.position == pytest.approx(np.sqrt(per_pose[:, :3].sum(axis=1).mean()), rel=1e-9)
    assert e.rotation == pytest.approx(np.sqrt(per_pose[:, 3:].sum(axis=1).mean()), rel=1e-9)
    assert e.combined == pytest.approx(np.hypot(e.position, model.length * e.rotation), rel=1e-9)

"""The simulator's sensor errors (issue 8, item 6), checked against what they should be,
independently of any estimator: AR(1) inclinometer noise (its lag-1 correlation and
variance), encoder counts (readings on the count, the error a dwell mean keeps), inclinometer
bias and scale (through the real message path), wild stamps and garbage in a written bag
(their rates, and replay rejecting garbage as ``decode_error``), the truth file recording
them, and recordings without them unchanged.

Units: metres, radians, seconds."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation
from scipy.stats import norm

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.cli.main import main
from cable_calibration.cli.simulate_bag import WILD_STAMP_SEC, read_sensors, truth_path, write_bag
from cable_calibration.io.bag_reader import read_raw
from cable_calibration.io.bag_writer import BagWriter
from cable_calibration.io.interfaces import typestore
from cable_calibration.intake.replay import replay
from cable_calibration.intake.router import IMU, JOINT_STATE, root_topic
from cable_calibration.io.settings import Settings
from cable_calibration.model import paper_robot
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.robot import Noise
from cable_calibration.model.rotations import log_so3, rot_z
from cable_calibration.sim.recording import RecordingPlan, apply_tilt_error, ar1_noise, record
from msg_adapters import imu_tilt, lengths_to_joint_state, tilt_state_to_imu
from msg_adapters.cdr import DECODERS, CdrError, decode_imu

SIGMA_TILT = float(np.deg2rad(0.001))  # rad, the default noise.tilt


def _record(seed: int, noise: Noise = Noise(), **plan):
    settings = Settings()
    truth = paper_robot.true_geometry(settings.convention())
    base = dict(n_poses=6, candidates=24, dwell=1.0)
    base.update(plan)
    return record(truth, settings.nominal(), np.random.default_rng(seed), RecordingPlan(**base), noise=noise)


def _rest(times: np.ndarray, dwells: np.ndarray, margin: float = 0.01):
    """For each dwell (start, end), the indices of ``times`` inside it, ``margin`` s from its ends."""
    return [np.flatnonzero((times > a + margin) & (times < b - margin)) for a, b in dwells]


def _true_tilts(rec, k: int) -> np.ndarray:
    """Tilt (rad) of inclinometer k's sensitive axis at each dwell pose, without errors."""
    axis = np.array([1.0, 0.0, 0.0]) if k == 0 else rot_z(np.pi / 2 + errors_of(rec.truth).gamma)[:, 0]
    return np.arcsin(rec.rotation[:, 2, :] @ axis)


def _measured_tilts(rec, k: int) -> np.ndarray:
    """Tilt (rad) of inclinometer k's sensitive axis in each sample's apparent frame."""
    return np.arcsin(np.clip(rec.tilt_rotations[k][:, 2, 0], -1, 1))


# --- Coloured inclinometer noise -------------------------------------------------------------


def _jittered_times(rng, n: int, rate: float = 100.0, jitter: float = 0.0005) -> np.ndarray:
    return np.sort(np.arange(n) / rate + rng.normal(0.0, jitter, n).clip(-0.4 / rate, 0.4 / rate))


def test_ar1_noise_has_the_asked_correlation_and_variance():
    rng = np.random.default_rng(11)
    n, sigma, tau = 200_000, 2.0, 0.3
    t = _jittered_times(rng, n)
    x = ar1_noise(rng.normal(0.0, sigma, (n, 2)), t, tau)
    phi = np.exp(-np.diff(t) / tau)  # per pair, from the actual (jittered) spacing
    # Lag-1 correlation, both columns pooled: sampling error sqrt((1 - phi^2) / pairs).
    r = np.sum(x[:-1] * x[1:]) / np.sum(x[:-1] ** 2)
    se_r = np.sqrt((1 - phi.mean() ** 2) / (2 * (n - 1)))
    assert abs(r - phi.mean()) < 4 * se_r, (r, phi.mean(), se_r)
    # Further lags follow exp(-lag dt / tau): lag 30 (0.3 s) about exp(-1).
    lag = 30
    r30 = np.sum(x[:-lag] * x[lag:]) / np.sum(x[:-lag] ** 2)
    expected30 = np.mean(np.exp(-(t[lag:] - t[:-lag]) / tau))
    assert abs(r30 - expected30) < 0.02, (r30, expected30)
    # Stationary variance sigma^2: effective samples n (1 - phi^2) / (1 + phi^2) per column.
    p = phi.mean()
    n_eff = 2 * n * (1 - p**2) / (1 + p**2)
    var = np.mean(x**2)
    assert abs(var / sigma**2 - 1) < 4 * np.sqrt(2 / n_eff), (var, sigma**2, n_eff)
    # The first sample is already stationary (no warm-up): the marginal is the white one's.
    starts = np.array([ar1_noise(rng.normal(0.0, sigma, (3, 1)), t[:3], tau)[0, 0] for _ in range(2000)])
    assert abs(np.var(starts) / sigma**2 - 1) < 4 * np.sqrt(2 / 2000)


def test_white_noise_path_is_untouched():
    w = np.random.default_rng(2).normal(size=(50, 2))
    assert ar1_noise(w, np.arange(50) / 100.0, 0.0) is w


@pytest.mark.parametrize("tau", [0.0, 0.1])
def test_recorded_tilt_noise_at_rest(tau):
    """At rest (no swing) the apparent tilt minus the true one is the noise. The simulator
    turns the frame about A's horizontal axes by w (each component sd noise.tilt): the axis'
    z component moves by cos(alpha) times w's component across it, its asin by that over
    cos(alpha), so the tilt noise has sd noise.tilt at any tilt, and lag-1 correlation
    exp(-dt / tau) (0 for white noise)."""
    rec = _record(30, n_poses=12, candidates=36, dwell=10.0, swing=0.0, tilt_noise_tau=tau)
    products, squares, phis = [], [], []
    for k in range(2):
        alpha = _true_tilts(rec, k)
        measured = _measured_tilts(rec, k)
        times = rec.tilt_times[k]
        for j, idx in enumerate(_rest(times, rec.dwells)):
            z = measured[idx] - alpha[j]
            products.append(z[:-1] * z[1:])
            squares.append(z**2)
            phis.append(np.exp(-np.diff(times[idx]) / tau) if tau > 0 else np.zeros(len(idx) - 1))
    products, squares, phis = (np.concatenate(v) for v in (products, squares, phis))
    pairs = len(products)
    p = phis.mean()
    r = products.sum() / squares.sum()
    # Sampling error of the lag-1 estimate, and the O(2 phi / segment) small-sample bias.
    assert abs(r - p) < 4 * np.sqrt((1 - p**2) / pairs) + 2 * p / 1000, (r, p, pairs)
    n_eff = len(squares) * (1 - p**2) / (1 + p**2)
    assert abs(squares.mean() / SIGMA_TILT**2 - 1) < 4 * np.sqrt(2 / n_eff), (np.sqrt(squares.mean()), SIGMA_TILT)
    if tau > 0:
        assert 0.85 < p < 0.95  # exp(-0.01 / 0.1): the noise is far from white


# --- Encoder counts --------------------------------------------------------------------------


def _quantized_moments(length: np.ndarray, res: float, sigma: float):
    """Mean and variance of res * round((length + n) / res), n ~ N(0, sigma^2), exactly (sum
    over the counts within 10 sigma)."""
    centre = np.round(length / res)
    frac = length / res - centre  # in counts, from the nearest count
    k = np.arange(-int(10 * sigma / res) - 2, int(10 * sigma / res) + 3)
    upper = norm.cdf(((k + 0.5) - frac[..., None]) * res / sigma)
    lower = norm.cdf(((k - 0.5) - frac[..., None]) * res / sigma)
    prob = upper - lower
    mean_counts = np.sum(prob * k, axis=-1)
    var_counts = np.sum(prob * k**2, axis=-1) - mean_counts**2
    return (mean_counts - frac) * res, var_counts * res**2  # bias of the mean (m) and variance (m^2)


def test_encoder_counts_and_the_error_they_leave_in_a_dwell_mean():
    res, sigma = 20e-6, 5e-6
    rec = _record(31, noise=Noise(cable=sigma), n_poses=20, candidates=60, dwell=2.0, cable_resolution=res)
    counts = rec.lengths / res
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6  # every reading is on a count
    true = encoder_readings(rec.truth, rec.position, rec.rotation)  # (dwells, 6)
    errors, bias2, var_mean, n = [], [], [], []
    for j, idx in enumerate(_rest(rec.length_times, rec.dwells)):
        readings = rec.lengths[idx]
        assert len(np.unique(readings, axis=0)) > 1  # noise dithers the count ...
        assert np.all(np.abs(readings - true[j]) < 0.5 * res + 6 * sigma)  # ... around the true length
        errors.append(readings.mean(axis=0) - true[j])
        bias, var = _quantized_moments(true[j], res, sigma)
        bias2.append(bias**2)  # the mean's systematic error, squared, per cable
        var_mean.append(var / len(idx))  # the variance of the mean of n independent readings
        n.append(len(idx))
    errors, bias2, var_mean = (np.array(v).ravel() for v in (errors, bias2, var_mean))
    rms, rms_expected = np.sqrt(np.mean(errors**2)), np.sqrt(np.mean(bias2 + var_mean))
    # A count 4x the noise: the mean keeps a pose-dependent error of about 1.3-1.5 um RMS ...
    assert 1.2e-6 < rms_expected < 1.6e-6, rms_expected
    # ... which the recording shows, within the sampling error of the mean squared error
    # (error = bias + m, m ~ N(0, var_mean): var(error^2) = 4 bias^2 var_mean + 2 var_mean^2).
    se_ms = np.sqrt(np.sum(4 * bias2 * var_mean + 2 * var_mean**2)) / len(errors)
    assert abs(rms**2 - rms_expected**2) < 4 * se_ms, (rms, rms_expected, se_ms)
    # ... several times noise / sqrt(n), which white noise alone would leave.
    assert rms > 3 * sigma / np.sqrt(np.mean(n)), (rms, sigma / np.sqrt(np.mean(n)))


def test_no_resolution_leaves_readings_off_the_count():
    rec = _record(31, noise=Noise(cable=5e-6))
    counts = rec.lengths / 20e-6
    assert np.median(np.abs(counts - np.round(counts))) > 0.1


# --- Inclinometer bias and scale -------------------------------------------------------------


def _imu_types():
    return typestore().types


@pytest.mark.parametrize("bias, scale", [(1.7e-4, 1e-3), (-0.05, -0.02), (0.1, 0.05)])
def test_bias_and_scale_read_through_the_message_path(bias, scale):
    """On random rotations, the tilt ``imu_tilt`` reads from the message of a turned frame is
    (1 + scale) alpha + bias, alpha the tilt it reads from the untouched frame: from the
    orientation, from the specific force, and after CDR serialization and decoding."""
    rng = np.random.default_rng(41)
    rot = Rotation.random(400, random_state=rng).as_matrix()
    alpha = np.arcsin(rot[:, 2, 0])
    keep = (np.abs(alpha) < np.deg2rad(75)) & (np.abs((1 + scale) * alpha + bias) < np.deg2rad(75))
    rot, alpha = rot[keep], alpha[keep]
    assert len(rot) > 250
    turned = apply_tilt_error(rot, bias, scale)
    # A rigid turn about a horizontal axis perpendicular to the sensitive axis.
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", turned, turned), np.broadcast_to(np.eye(3), turned.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(turned), 1.0, atol=1e-12)
    step = log_so3(np.einsum("nij,nkj->nik", turned, rot))
    assert np.max(np.abs(step[:, 2])) < 1e-12
    assert np.max(np.abs(np.einsum("ni,ni->n", step, rot[:, :, 0]))) < 1e-12
    types, store = _imu_types(), typestore()
    errors = []
    for r, t, a in zip(rot, turned, alpha):
        want = (1 + scale) * a + bias
        plain = tilt_state_to_imu(r, 1.0, "s", specific_force=9.7, types=types)
        msg = tilt_state_to_imu(t, 1.0, "s", specific_force=9.7, types=types)
        read_alpha = imu_tilt(plain)
        from_orientation = imu_tilt(msg)
        decoded = decode_imu(bytes(store.serialize_cdr(msg, IMU)))
        msg.orientation_covariance[0] = -1.0  # orientation absent: the specific force is read
        from_force = imu_tilt(msg)
        errors.append([read_alpha - a, from_orientation - want, from_force - want, imu_tilt(decoded) - want])
    errors = np.abs(np.array(errors))
    assert errors.max() < 1e-9, errors.max(axis=0)


def test_bias_and_scale_in_a_recording():
    bias, scale = (1e-3, -2e-3), (2e-3, -1e-3)
    rec = _record(51, n_poses=10, candidates=30, dwell=2.0, swing=0.0, tilt_bias=bias, tilt_scale=scale)
    for k in range(2):
        alpha = _true_tilts(rec, k)
        measured = _measured_tilts(rec, k)
        z = []
        for j, idx in enumerate(_rest(rec.tilt_times[k], rec.dwells)):
            want = (1 + scale[k]) * alpha[j] + bias[k]
            z.append((measured[idx].mean() - want) / (SIGMA_TILT / np.sqrt(len(idx))))
        assert np.max(np.abs(z)) < 4.5, z  # the dwell means are the reported tilts, within their noise
        assert 0.3 < np.sqrt(np.mean(np.square(z))) < 2.0


def test_zero_errors_record_what_was_recorded_before():
    """Options at 0 take today's path: the same arrays bit for bit as a plan without them, and
    the values the simulator gave before they existed (recorded from commit 7eef94b with
    this seed; any change in the draws or the model moves them far more than 1e-12)."""
    kwargs = dict(n_poses=5, candidates=20, dwell=1.0, outlier_rate=0.01, dropouts=1)
    a = _record(3, **kwargs)
    b = _record(3, **kwargs, tilt_noise_tau=0.0, cable_resolution=0.0, tilt_bias=(0.0, 0.0), tilt_scale=(0.0, 0.0))
    for x, y in [(a.length_times, b.length_times), (a.lengths, b.lengths), (a.dwells, b.dwells)]:
        assert np.array_equal(x, y)
    for k in range(2):
        assert np.array_equal(a.tilt_times[k], b.tilt_times[k])
        assert np.array_equal(a.tilt_rotations[k], b.tilt_rotations[k])
        assert np.array_equal(a.tilt_force[k], b.tilt_force[k])
    assert (len(a.length_times), [len(t) for t in a.tilt_times]) == (1277, [977, 1277])
    before_lengths = [
        [
            0.8934502200865901,
            0.944576972879704,
            0.8845777406753683,
            0.815607055012146,
            0.8958496954733859,
            0.950762600888083,
        ],
        [
            0.9511567745891668,
            0.9406953082028934,
            0.8348289620680386,
            0.7283443248094738,
            0.9591708142067535,
            0.9442695503681307,
        ],
        [
            0.7171209023394285,
            0.7935526978051933,
            0.8716753679980507,
            0.7982162423752828,
            0.88544368138325,
            0.8967068721155804,
        ],
    ]
    np.testing.assert_allclose(a.lengths[[0, 100, -1]], before_lengths, rtol=1e-12, atol=0)
    before_rotations = [
        [
            [0.49999800279222617, -0.002581800211194606, 0.001422165444841554, 0.002160118524047089],
            [0.31485778477918747, -0.06426821159738728, 0.03783637227437354, 0.05513565355905273],
            [0.41670423996286143, 0.3584508179329011, -0.15349893577000195, -0.3239922950152014],
        ],
        [
            [0.8616195534699339, -0.004973880785837416, 0.0041377328679425805, -0.002775533799812258],
            [0.9453120595281322, -0.0634815837504988, 0.05409521297159635, -0.03815051391198014],
            [0.8317232645189934, 0.35843644315932777, -0.32262251255473656, 0.15632401091722442],
        ],
    ]
    for k in range(2):
        got = a.tilt_rotations[k][[0, 50, -1]].reshape(-1, 9)[:, [0, 2, 6, 7]]
        np.testing.assert_allclose(got, before_rotations[k], rtol=1e-12, atol=1e-15)


def test_plan_refuses_bad_sensor_errors():
    for bad in (
        dict(tilt_noise_tau=-0.1),
        dict(cable_resolution=float("nan")),
        dict(tilt_bias=(0.0,)),
        dict(tilt_scale=(-1.0, 0.0)),
    ):
        with pytest.raises(ValueError):
            RecordingPlan(**bad)


# --- Bags: wild stamps, garbage, the truth file ----------------------------------------------


def _binomial_ok(k: int, n: int, p: float) -> bool:
    return abs(k - n * p) < 4 * np.sqrt(n * p * (1 - p)) + 1


def test_wild_stamps_and_garbage_in_a_written_bag(tmp_path):
    settings = Settings()
    rec = _record(
        61, n_poses=5, candidates=20, dwell=2.0, cable_resolution=1e-6, tilt_noise_tau=0.2, tilt_bias=(1e-3, 0.0)
    )
    wild_rate, garbage_rate = 0.1, 0.05
    bag = tmp_path / "glitches"
    truth_file = write_bag(
        rec, bag, settings, wild_stamp_rate=wild_rate, garbage_rate=garbage_rate, rng=np.random.default_rng(62)
    )
    sensors = read_sensors(truth_file)
    wanted = {
        root_topic(settings[f"topics.{name}"]): kind
        for name, kind in (("joint_states", JOINT_STATE), ("inclinometer_1", IMU), ("inclinometer_2", IMU))
    }
    messages = {t: 0 for t in wanted}
    garbage = {t: 0 for t in wanted}
    wild = {t: 0 for t in wanted}
    for topic, log_time, data in read_raw(bag, wanted):
        messages[topic] += 1
        try:
            msg = DECODERS[wanted[topic]](data)
        except CdrError:
            garbage[topic] += 1
            continue
        stamp = msg.header.stamp
        if stamp.sec == WILD_STAMP_SEC:
            wild[topic] += 1
            assert abs((log_time % 1_000_000_000) - stamp.nanosec) < 1000  # only the seconds jump
        else:
            assert abs(log_time - (stamp.sec * 1_000_000_000 + stamp.nanosec)) < 1000  # log time is right
    expected_counts = {len(rec.length_times), len(rec.tilt_times[0]), len(rec.tilt_times[1])}
    assert set(messages.values()) == expected_counts and sum(messages.values()) > 3000
    for topic in wanted:
        drawn = sensors["messages"][topic]
        assert (drawn["messages"], drawn["garbage"], drawn["wild_stamps"]) == (
            messages[topic],
            garbage[topic],
            wild[topic],
        )
        assert _binomial_ok(garbage[topic], messages[topic], garbage_rate), (topic, garbage[topic], messages[topic])
        assert _binomial_ok(wild[topic], messages[topic] - garbage[topic], wild_rate), (
            topic,
            wild[topic],
            messages[topic],
        )
    # The truth file records the sensor model too.
    assert sensors["wild_stamp_rate"] == wild_rate and sensors["garbage_rate"] == garbage_rate
    assert sensors["cable_resolution"] == 1e-6 and sensors["tilt_noise_tau"] == 0.2
    assert sensors["tilt_bias"] == [1e-3, 0.0] and sensors["tilt_scale"] == [0.0, 0.0]
    assert sensors["noise_cable"] == Noise().cable and sensors["noise_tilt"] == Noise().tilt
    # Replay counts every garbage message as a decode error, by topic, and goes on.
    out = replay(bag, settings)
    assert {t: out.router.rejected[(t, "decode_error")] for t in wanted} == garbage
    assert out.messages == sum(messages.values())


def test_simulate_command_writes_glitches_and_sensor_truth(tmp_path, capsys):
    out = tmp_path / "sim"
    args = ["--poses", "4", "--candidates", "16", "--dwell", "1", "--seed", "3"]
    errors = [
        "--tilt-noise-tau",
        "0.3",
        "--cable-resolution",
        "2e-5",
        "--tilt-bias",
        "1e-3",
        "-0.002",
        "--tilt-scale",
        "1e-3",
        "0",
    ]
    glitches = ["--wild-stamp-rate", "0.05", "--garbage-rate", "0.02"]
    assert main(["simulate", "--out", str(out), *args, *errors, *glitches]) == 0
    sensors = read_sensors(truth_path(out))
    assert sensors["tilt_noise_tau"] == 0.3 and sensors["cable_resolution"] == 2e-5
    assert sensors["tilt_bias"] == [1e-3, -2e-3] and sensors["tilt_scale"] == [1e-3, 0.0]
    assert (sensors["wild_stamp_rate"], sensors["garbage_rate"]) == (0.05, 0.02)
    written = yaml.safe_load(truth_path(out).read_text())["simulation"]
    assert written["plan"]["tilt_noise_tau"] == 0.3 and written["bag"] == {
        "wild_stamp_rate": 0.05,
        "garbage_rate": 0.02,
    }
    garbage = sum(v["garbage"] for v in sensors["messages"].values())
    assert garbage > 0
    capsys.readouterr()
    main(["replay", str(out), "--quiet"])
    assert f"'decode_error': {garbage}" in capsys.readouterr().out
    # The same seed without the bag's glitches gives the same recording: the same cable samples.
    plain = tmp_path / "plain"
    assert main(["simulate", "--out", str(plain), *args, *errors]) == 0
    counts = read_sensors(truth_path(plain))["messages"]
    assert {t: v["messages"] for t, v in counts.items()} == {t: v["messages"] for t, v in sensors["messages"].items()}
    assert main(["simulate", "--out", str(tmp_path / "bad"), *args, "--garbage-rate", "1.5"]) == 2
    assert main(["simulate", "--out", str(tmp_path / "bad"), *args, "--cable-resolution", "-1"]) == 2


def test_bag_writer_writes_raw_bytes_as_given(tmp_path):
    types = typestore().types
    path = tmp_path / "raw"
    msg = lengths_to_joint_state([1.0, 2.0], ["a", "b"], 5.25, types=types)
    junk = bytes(range(7))
    with BagWriter(path) as bag:
        bag.add_topic("/j", JOINT_STATE)
        cdr = bag.serialize("/j", msg)
        bag.write("/j", msg, 1)
        bag.write_serialized("/j", junk, 2)
        bag.write_serialized("/j", cdr[:-3], 3)
    got = list(read_raw(path, {"/j": JOINT_STATE}))
    assert [(t, bytes(d)) for _, t, d in got] == [(1, cdr), (2, junk), (3, cdr[:-3])]
    assert list(DECODERS[JOINT_STATE](got[0][2]).position) == [1.0, 2.0]
    for _, _, data in got[1:]:
        with pytest.raises(CdrError):
            DECODERS[JOINT_STATE](data)

"""``cable-calibration replay``: a recorded bag through the same loop as the node, offline
(:func:`cable_calibration.intake.replay.replay`), and what it took in, decided and found
printed (the residuals over the window, the geometry against the nominal, the noise the
residuals imply); ``--output`` writes the result as a params file."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..io.settings import Settings
from .report import geometry_table


def _progress(done: int, total: int, result) -> None:
    cal = result.calibrator
    print(
        f"replay: {100.0 * done / max(total, 1):5.1f}% ({done}/{total} messages), "
        f"{len(cal.window)} poses in the window, "
        f"{cal.counters.identifications} identifications",
        file=sys.stderr,
        flush=True,
    )


def _replay(args: argparse.Namespace) -> int:
    from ..intake.replay import replay

    settings = Settings.from_file(args.params_file)
    t0 = time.perf_counter()
    out = replay(args.bag, settings, progress=None if args.quiet else _progress)
    print(f"Replayed {args.bag}: {out.messages} messages in {time.perf_counter() - t0:.2f} s")
    _print_intake(out)
    for i, d in enumerate(out.decisions, 1):
        print(f"identification {i}: {d.summary}")
    cal = out.calibrator
    if len(cal.window):
        _print_window_residuals(cal, args.bag, args.plot)
    if cal.state.status == "calibrated":
        _print_calibrated(cal, settings)
    for w in _replay_warnings(cal):
        print(f"warning: {w}")
    if args.output:
        _write_replay_result(args.output, cal, settings, Path(args.bag).name)
    return 0 if cal.state.status == "calibrated" else 1


def _print_intake(out) -> None:
    """What a replay's router and rest-pose extractor took in, kept and dropped, and its window."""
    cal, router = out.calibrator, out.router
    counts = cal.extractor.summary()
    print(f"messages used: {dict(router.accepted)}; rejected: {router.rejected_by_reason() or 'none'}")
    rejected = {k[len("rejected_") :]: v for k, v in counts.items() if k.startswith("rejected_")}
    dropped = ", ".join(f"{k}: {v}" for k, v in counts.items() if k.startswith("sample_") or k == "time_jump")
    print(
        f"dwells: {counts.get('dwells_found', 0)} found, {counts.get('dwells_kept', 0)} kept, "
        f"rejected {rejected or 'none'}; samples dropped: {{{dropped}}}"
    )
    print(f"window: {len(cal.window)} poses; {dict(cal.counters.window)}")


def _print_window_residuals(cal, bag: str, plot: str | None) -> None:
    """The residuals over the window, nominal and current geometry (and their figure at ``plot``)."""
    from ..estimation.residuals import explain

    obs = cal.window.observations()
    p0 = np.array([e.position for e in cal.window.entries])
    r0 = np.array([e.rotation for e in cal.window.entries])
    before = explain(cal.nominal, obs, p0, r0)
    after = explain(cal.state.geometry, obs, p0, r0)
    shown = [(s.rms_name, *s.reading_shown) for s in obs.sensors.all]
    rms = ", ".join(f"{n} {before.rms[n] * k:.3g} -> {after.rms[n] * k:.3g} {unit}" for n, k, unit in shown)
    print(
        f"residual RMS over the window, nominal -> current: {rms}; "
        f"median chi2 per pose {before.median_chi2:.3g} -> {after.median_chi2:.3g}"
    )
    if plot:
        from ..model.rotations import roll_pitch_yaw
        from ..report.figures import replay_plot

        angles = roll_pitch_yaw(after.rotation)[:, :2]
        replay_plot(plot, before, after, angles, f"{bag}: {cal.state.status}, {len(obs)} poses")
        print(f"plot written to {plot}")


def _print_calibrated(cal, settings: Settings) -> None:
    """The calibrated geometry against the nominal one, and the noise its residuals imply."""
    state = cal.state
    print(
        f"\ngeometry ({state.status}, {state.poses_used} poses, chi2/dof {state.chi2_dof:.3f}, "
        f"condition {state.condition_number:.3g}):"
    )
    print(geometry_table(cal.nominal, state.geometry, state.std))
    implied = ", ".join(
        f"{g.label} {noise * 1e6:.3g} {'um' if g.unit == 'm' else 'urad'} (configured {g.configured * 1e6:.3g})"
        for (g, _), noise in zip(settings.sensors().noise_groups, state.noise)
    )
    print(f"noise the residuals imply (per sample): {implied}")


def _replay_warnings(cal) -> list[str]:
    """What a replay's user should know: too few poses, no estimate accepted, the last accepted
    decision's warnings, the stretch source's."""
    warnings = []
    if len(cal.window) < cal.min_poses:
        warnings.append(
            f"only {len(cal.window)} rest poses: fewer than window.min_poses = {cal.min_poses}, nothing identified"
        )
    if cal.state.status != "calibrated":
        warnings.append("no estimate was accepted: the nominal geometry stands")
    last = cal.counters.last_decision
    if last is not None and last.accepted and last.warnings:
        warnings += list(last.warnings)
    if cal.stretch.warning:
        warnings.append(cal.stretch.warning)
    return warnings


def _write_replay_result(output: str, cal, settings: Settings, bag_name: str) -> None:
    """The replay's result as a params file at ``output``."""
    from ..io.params_files import write_params_file
    from ..io.published import published_values

    state = cal.state
    header = f"cable_calibration replay of {bag_name}: {state.status}, {state.poses_used} poses"
    values = published_values(state, cal.counters.last_summary)
    values["robot.name"] = settings["robot.name"]  # whose result it is (the report checks it)
    write_params_file(output, values, header=header)
    print(f"parameters written to {output}")


def add_replay(sub) -> None:
    rep = sub.add_parser("replay", help="calibrate from a rosbag2 MCAP bag, offline (no DDS)")
    rep.add_argument("bag", help="a .mcap file or a rosbag2 folder")
    rep.add_argument("--params-file", help="ROS params file (default: the paper's robot)")
    rep.add_argument("--output", help="write the result as a ROS params file (ros2 param dump layout)")
    rep.add_argument("--plot", help="write residuals and pose coverage as a PNG")
    rep.add_argument("--quiet", action="store_true", help="no progress lines")
    rep.set_defaults(func=_replay)

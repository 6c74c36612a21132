"""The node's state on disk (JSON): the accepted geometry and the window, saved atomically
and restored at start. A state belongs to one robot configuration: its file names the robot
and a fingerprint of what the estimate depends on (nominal geometry, frame convention, cable
joints); another robot's or another configuration's state is refused."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from ..online.calibrator import CalibrationState
from .settings import Settings
from ..errors import StateError
from ..model.geometry import Geometry
from .atomic import atomic_write
from ..online.rest_poses import RestPose

FORMAT = 1


def fingerprint(settings: Settings) -> str:
    """Hash of the settings a saved estimate depends on."""
    keys = ("robot.name", "robot.cable_joints", "nominal.base_attachments", "nominal.platform_attachments",
            "nominal.cable_offsets", "nominal.inclinometer_gamma", "convention.base_origin", "convention.base_x_axis",
            "convention.platform_origin")  # fmt: skip
    blob = json.dumps([settings[k] for k in keys], sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def save_state(path: str | Path, settings: Settings, state: CalibrationState, window: list[RestPose]) -> None:
    data = {
        "format": FORMAT,
        "robot": settings["robot.name"],
        "fingerprint": fingerprint(settings),
        "state": {
            "geometry": state.geometry.to_vector().tolist(),
            "std": [float(x) if np.isfinite(x) else -1.0 for x in state.std],
            "status": state.status,
            "residual_rms_cable": state.residual_rms_cable,
            "residual_rms_tilt": state.residual_rms_tilt,
            "chi2_dof": state.chi2_dof,
            "poses_used": state.poses_used,
            "condition_number": state.condition_number,
            "updated_at": state.updated_at,
            "updates": state.updates,
            "nominal_rms_cable": state.nominal_rms_cable,
            "nominal_rms_tilt": state.nominal_rms_tilt,
        },
        "window": [
            {
                "start": p.start,
                "end": p.end,
                "readings": p.readings.tolist(),
                "tilts": p.tilts.tolist(),
                "sigma_readings": p.sigma_readings.tolist(),
                "sigma_tilts": p.sigma_tilts.tolist(),
                "n_lengths": p.n_lengths,
                "n_tilts": list(p.n_tilts),
            }
            for p in window
        ],
    }
    # JSON, not YAML: the node writes this after every update, and Python's YAML writer takes
    # tens of milliseconds for a full window, time the sensor callbacks would wait for.
    atomic_write(path, json.dumps(data, indent=1, allow_nan=True))


def load_state(path: str | Path, settings: Settings) -> tuple[CalibrationState, list[RestPose]]:
    """The saved state and window; :class:`StateError` if the file is corrupt or belongs to
    another robot configuration."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise StateError(f"state file {path} cannot be read: {err}") from err
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise StateError(f"state file {path} is not a cable_calibration state (format {FORMAT})")
    if data.get("robot") != settings["robot.name"]:
        raise StateError(f"state file {path} belongs to robot {data.get('robot')!r}, not {settings['robot.name']!r}")
    if data.get("fingerprint") != fingerprint(settings):
        raise StateError(f"state file {path} was saved for another configuration of {settings['robot.name']!r} (nominal geometry, convention or joints differ)")
    try:
        s = data["state"]
        std = np.array(s["std"], dtype=float)
        if std.shape != (43,):
            raise ValueError(f"std has {std.size} values, expected 43")
        state = CalibrationState(
            geometry=Geometry.from_vector(np.array(s["geometry"], dtype=float)),
            std=np.where(std < 0, np.inf, std),
            status=str(s["status"]),
            residual_rms_cable=float(s["residual_rms_cable"]),
            residual_rms_tilt=float(s["residual_rms_tilt"]),
            chi2_dof=float(s["chi2_dof"]),
            poses_used=int(s["poses_used"]),
            condition_number=float(s["condition_number"]),
            updated_at=float(s["updated_at"]),
            updates=int(s["updates"]),
            nominal_rms_cable=float(s.get("nominal_rms_cable", float("nan"))),
            nominal_rms_tilt=float(s.get("nominal_rms_tilt", float("nan"))),
        )
        window = []
        for w in data["window"]:
            pose = RestPose(
                start=float(w["start"]),
                end=float(w["end"]),
                readings=np.array(w["readings"], dtype=float).reshape(6),
                tilts=np.array(w["tilts"], dtype=float).reshape(2),
                sigma_readings=np.array(w["sigma_readings"], dtype=float).reshape(6),
                sigma_tilts=np.array(w["sigma_tilts"], dtype=float).reshape(2),
                n_lengths=int(w["n_lengths"]),
                n_tilts=(int(w["n_tilts"][0]), int(w["n_tilts"][1])),
            )
            arrays = (pose.readings, pose.tilts, pose.sigma_readings, pose.sigma_tilts)
            if not all(np.all(np.isfinite(a)) for a in arrays) or np.any(pose.sigma_readings <= 0) or np.any(pose.sigma_tilts <= 0):
                raise ValueError("a window pose holds non-finite or non-positive values")
            window.append(pose)
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise StateError(f"state file {path} is corrupt: {err}") from err
    return state, window

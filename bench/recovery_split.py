"""Where a closed-loop recovery's rest poses go, read off a run's logs (for bench/closed_loop.py).

The node logs on the wall clock (rclpy's ``[LEVEL] [wall stamp] [node]: text``), the targets
in ``errors.json`` carry simulated time. The controller's log lines of each geometry taken
into use ("geometry K ... in use from S s") give both clocks at once: a line through
them, piecewise (the simulator's pace varies with the machine's load), maps the node's wall
stamps to simulated time. Then the targets reached (rest poses) are
counted in each phase: the change to its finding, to the start of the recovery
identification (``change.recovery_poses`` of the changed robot in), while it runs, and to the
controller's switch to it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LOG_LINE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[[^\]]*\]: (.*)$")
SWITCH = re.compile(r"geometry (\d+) .*in use from ([\d.]+) s")
TOOK = re.compile(r"identification on (\d+) poses \(([\d.]+) s\)")
COURSE = ("change found", "identification abandoned", "identification on", "resolved", "not confirmed")


def log_lines(path: Path) -> list[tuple[float, str]]:
    """(wall stamp, text) of each rclpy log line of ``path`` (none if it does not exist)."""
    out = []
    for raw in path.read_text(errors="replace").splitlines() if path.exists() else []:
        m = LOG_LINE.match(raw)
        if m:
            out.append((float(m.group(2)), m.group(3)))
    return out


def change_course(node_log: Path) -> list[tuple[float, str]]:
    """The node log's lines of a change's course from the first 'change found' on: (wall
    stamp, text)."""
    lines = [(t, text) for t, text in log_lines(node_log) if any(k in text for k in COURSE)]
    start = next((t for t, text in lines if "change found" in text), None)
    return [] if start is None else [(t, text) for t, text in lines if t >= start]


@dataclass(frozen=True)
class Split:
    """Rest poses (targets reached) in each phase of a recovery, and the phases' bounds in
    simulated time (s): the change (``change``), found (``found``), the recovery
    identification started (``started``) and finished (``finished``, its wall time
    ``fit_wall_s``), taken into use (``switched``). ``abandoned``: identifications abandoned."""

    change: float
    found: float
    started: float
    finished: float
    switched: float
    fit_wall_s: float
    counts: tuple[int, int, int, int]
    abandoned: int

    def describe(self) -> str:
        a, b, c, d = self.counts
        return (
            f"{a} until the change is found ({self.found:.1f} s), {b} until the recovery identification starts "
            f"({self.started:.1f} s), {c} while it runs ({self.fit_wall_s:.1f} s of wall time, "
            f"to {self.finished:.1f} s), "
            f"{d} until the controller takes it into use ({self.switched:.1f} s); "
            f"{self.abandoned} identification(s) abandoned"
        )


def recovery_split(node_log: Path, controller_log: Path, stamps: np.ndarray, change: float) -> Split | None:
    """The split of the recovery after the change at ``change`` (s simulated; ``stamps``: the
    targets' stamps, s), or None when the logs do not show one (no change found, no
    identification after it, fewer than two switches to map the clocks with)."""
    course = change_course(node_log)
    pairs = [(t, float(m.group(2))) for t, text in log_lines(controller_log) if (m := SWITCH.search(text))]
    fits = [(t, m) for t, text in course if (m := TOOK.search(text)) and "accepted" in text]
    if not course or not fits or len(pairs) < 2:
        return None
    wall, simulated = np.array(pairs).T

    def sim(t: float) -> float:  # between two switches: the clocks' rate over that stretch
        k = int(np.clip(np.searchsorted(wall, t), 1, len(wall) - 1))
        return float(simulated[k - 1] + (t - wall[k - 1]) * (simulated[k] - simulated[k - 1]) / (wall[k] - wall[k - 1]))

    found = course[0][0]
    end, took = fits[0][0], float(fits[0][1].group(2))
    switched = next((s for w, s in pairs if w >= end), sim(end))
    bounds = [change, sim(found), sim(end - took), sim(end), switched]
    counts = tuple(int(np.count_nonzero((stamps > lo) & (stamps <= hi))) for lo, hi in zip(bounds, bounds[1:]))
    abandoned = sum("identification abandoned" in text for _, text in course)
    return Split(change, bounds[1], bounds[2], bounds[3], switched, took, counts, abandoned)

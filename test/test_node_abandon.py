"""The node gives up an identification a change made stale, live over DDS: a recording in which
cable 2's encoder offset jumps by 3 mm after rest pose 42 is played into a node in two parts.
After the first part (the robot before the change) the node is calibrated; then the test stops
the node's identification process (SIGSTOP: a real worker made as slow as the test wants, no
mock) and asks ``~/calibrate_now``, whose identification on the whole window so hangs in it.
The second part brings the change: the node abandons the hung identification at once (a log
line, the count on /diagnostics), answers the waiting call, replaces the process (the stopped
one reaped, no zombie) and recovers on the new one: its parameters carry the changed robot."""

from __future__ import annotations

import os
import re
import signal
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_until
from ros_helpers import CONFIG, NodeProcess, run_cli
from test_node import _descendants, _geometry

from cable_calibration.cli.simulate_bag import write_bag
from cable_calibration.io.settings import Settings
from cable_calibration.sim.changes import RobotChange, World
from cable_calibration.ros.worker import IdentificationProcess
from cable_calibration.sim.recording import Recording, RecordingPlan, record

NAME = "cc_abandon"
AT = 42  # the first rest pose of the changed robot
SPLIT = 40  # the second part starts with the move into this rest pose
JUMP = 3e-3  # m, cable 2's offset


def _part(recording: Recording, start: float, end: float) -> Recording:
    """The samples of ``recording`` stamped in [start, end) (s), and the dwells within."""

    def within(times):
        return (times >= start) & (times < end)

    rows = within(recording.length_times)
    dwells = (recording.dwells[:, 0] >= start) & (recording.dwells[:, 1] < end)
    tilts = [within(t) for t in recording.tilt_times]
    return replace(
        recording,
        length_times=recording.length_times[rows],
        lengths=recording.lengths[rows],
        efforts=None if recording.efforts is None else recording.efforts[rows],
        swivels=None if recording.swivels is None else recording.swivels[rows],
        tilt_times=[t[k] for t, k in zip(recording.tilt_times, tilts)],
        tilt_rotations=[r[k] for r, k in zip(recording.tilt_rotations, tilts)],
        tilt_force=[f[k] for f, k in zip(recording.tilt_force, tilts)],
        dwells=recording.dwells[dwells],
        position=recording.position[dwells],
        rotation=recording.rotation[dwells],
        dropouts=[],
    )


@pytest.fixture(scope="module")
def two_parts(tmp_path_factory, truth):
    """The recording's two bags (before the change; from the move into rest pose SPLIT on) and
    the changed robot's geometry."""
    settings = Settings.from_file(CONFIG)
    plan = RecordingPlan(
        n_poses=72, length_rate=25.0, tilt_rate=25.0, min_move=0.8, changes=(RobotChange(AT, offset_jump=((1, JUMP),)),)
    )
    recording = record(truth, settings.nominal(), np.random.default_rng(21), plan)
    assert not recording.outside and not recording.dropouts  # _part keeps neither
    split = 0.5 * (recording.dwells[SPLIT - 1, 1] + recording.dwells[SPLIT, 0])
    folder = tmp_path_factory.mktemp("abandon")
    bags = []
    for k, (start, end) in enumerate(((-np.inf, split), (split, np.inf))):
        path = folder / f"part{k + 1}"
        write_bag(_part(recording, start, end), path, settings)
        bags.append(path)
    return bags, World(truth, plan.changes).at(plan.n_poses - 1)[0]


def _identification_process(node: NodeProcess) -> int:
    """The pid of the node's identification process (not its guidance process)."""
    for pid in _descendants(node.proc.pid):
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if b"cable_calibration.ros.worker" in args and b"identification" in args:
            return pid
    pytest.fail(f"no identification process among the node's children:\n{node.text()[-2000:]}")


def _gone(pid: int) -> bool:
    """Has ``pid`` ended and been reaped (no zombie left)?"""
    return not Path(f"/proc/{pid}").exists()


def _play(bag: Path) -> None:
    player = subprocess.run(
        run_cli("play", str(bag), "--rate", "8", "--wait", "20"), capture_output=True, text=True, timeout=600
    )
    assert player.returncode == 0, player.stderr


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_abandon_replaces_the_process_and_reaps_the_old_one():
    """A job in flight in a stopped child: abandon() kills and reaps that child (gone from
    /proc, no zombie), starts a new one at once, drops the abandoned job's result and serves
    the next job; with nothing in flight it does nothing."""
    results = []
    worker = IdentificationProcess(lambda *r: results.append(r))
    worker.start()
    try:
        assert wait_until(lambda: worker.ready, 30), "the identification process did not come up"
        assert worker.abandon() is None  # nothing in flight: the child stays
        old = worker.pid
        os.kill(old, signal.SIGSTOP)  # the job below hangs in it
        seq = worker.submit("not a job")
        assert worker.abandon() == seq
        assert _gone(old), "the abandoned child was not reaped"
        assert worker.pid not in (None, old)
        assert wait_until(lambda: worker.ready, 30), "no new identification process"
        again = worker.submit("not a job either")  # fails in run_job: an error result, of this job
        assert wait_until(lambda: results, 30), "the new process answered nothing"
        assert [r[0] for r in results] == [again] and results[0][1] is None and results[0][2]
    finally:
        worker.close()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_abandon_when_no_new_process_can_start(monkeypatch):
    """The system refuses a new process (EMFILE, injected where the spawn asks for its pipes):
    abandon() still gives the job up (the old child killed and reaped, its result never
    delivered), logs why, and the next submit() starts a process and is served."""
    import errno

    results, errors = [], []

    class Log:
        def error(self, text):
            errors.append(text)

        def warning(self, text):
            pass

    worker = IdentificationProcess(lambda *r: results.append(r), logger=Log())
    worker.start()
    try:
        assert wait_until(lambda: worker.ready, 30), "the identification process did not come up"
        old = worker.pid
        os.kill(old, signal.SIGSTOP)
        seq = worker.submit("not a job")
        spawn = IdentificationProcess._spawn

        def refused(_self):
            raise OSError(errno.EMFILE, "Too many open files")

        monkeypatch.setattr(IdentificationProcess, "_spawn", refused)
        assert worker.abandon() == seq
        assert _gone(old) and worker.pid is None
        assert errors and f"abandoning job {seq}" in errors[0]
        monkeypatch.setattr(IdentificationProcess, "_spawn", spawn)
        again = worker.submit("not a job either")
        assert wait_until(lambda: results, 60), "no process served the next job"
        assert [r[0] for r in results] == [again]
    finally:
        worker.close()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_change_abandons_the_running_identification(ros, two_parts, tmp_path):
    (before, after), changed = two_parts
    node = NodeProcess(tmp_path, NAME, params=("identification.period_s:=15.0",))
    client = ros.client(NAME)
    caller = None
    try:
        node.wait_up(client)
        _play(before)

        def calibrated_and_idle(_status, values):
            return values["status"] == "calibrated" and values["identifications_pending"] == "0"

        ros.diagnostics.wait(NAME, calibrated_and_idle, 120, "calibrated on the robot before the change")
        assert "change found" not in node.text()
        stopped = _identification_process(node)
        os.kill(stopped, signal.SIGSTOP)
        caller = subprocess.Popen(
            run_cli("call", "calibrate_now", "--node", NAME), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        ros.diagnostics.wait(NAME, lambda _s, v: v["identification_running"] == "True", 60, "identifying")

        _play(after)
        out, err = caller.communicate(timeout=120)
        assert "calibrate_now: identification abandoned: change found" in out, (out, err, node.text()[-3000:])
        assert caller.returncode != 0  # the call failed, and said why
        assert wait_until(lambda: _gone(stopped), 10, step=0.05), "the abandoned process was not reaped"
        assert re.search(r"identification abandoned: change found \(identification \d+ on \d+ poses", node.text())

        def resolved():
            values = client.get(["calibration.changes_detected", "calibration.last_change"])
            return values["calibration.changes_detected"] >= 1 and "resolved" in values["calibration.last_change"]

        assert wait_until(resolved, 120, step=1.0), f"{client.get(['calibration.last_change'])}\n{node.text()[-3000:]}"
        last = client.get(["calibration.last_change"])["calibration.last_change"]
        assert re.search(r"cable 2 offset \+(2\.9[5-9]|3\.0[0-5]) mm", last), last
        geometry = _geometry(client)
        sd = np.asarray(client.get(["calibration.std.cable_offsets"])["calibration.std.cable_offsets"])
        assert abs(geometry.offsets[1] - changed.offsets[1]) < max(4 * sd[1], 2e-4)
        _, values = ros.diagnostics.wait(NAME, timeout=15)
        assert values["abandoned"] == "1", values
        fresh = _identification_process(node)
        assert fresh != stopped
    finally:
        if caller is not None and caller.poll() is None:
            caller.kill()
            caller.wait(timeout=30)
        assert node.stop() == 0
    assert wait_until(lambda: _gone(fresh), 10, step=0.05), "the node's identification process outlived it"

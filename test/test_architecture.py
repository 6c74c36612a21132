import subprocess
import sys

CORE = [
    "geometry", "kinematics", "pose_solver", "measurement", "identification", "identifiability", "observability",
    "simulation", "recording", "rest_poses", "window", "acceptance", "calibrator", "accuracy", "rotations",
]  # fmt: skip


def test_the_numeric_core_imports_no_ros():
    code = "import sys\n" + "".join(f"import cable_calibration.{m}\n" for m in CORE)
    code += "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'sensor_msgs', 'mcap', 'msg_adapters')]\nprint(bad)\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"the core pulled in {out}"

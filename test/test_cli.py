import re

from cable_calibration.cli.main import main


def test_demo_calibrates_the_papers_robot(capsys):
    assert main(["demo", "--poses", "60", "--candidates", "150", "--test-poses", "50", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "status converged" in out
    assert "= the 7 gauge directions" in out
    before = float(re.search(r"nominal +position RMS +([\d.]+) mm", out).group(1))
    after = float(re.search(r"calibrated +position RMS +([\d.]+) mm", out).group(1))
    assert before > 10.0 and after < 2.0  # from centimetres to the sub-millimetre level


def test_bad_params_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cable_calibration: {ros__parameters: {noise: {cable: 0.0}}}\n")
    assert main(["demo", "--params-file", str(bad)]) == 2
    assert "noise.cable must be > 0, got 0.0" in capsys.readouterr().err

"""The README's table of settings is the one the settings table makes, and the bundled
params file of the reference robot writes out exactly the declared defaults."""
from pathlib import Path

import pytest

from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings import DEFAULTS, SCHEMA, markdown_table

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_table_is_the_generated_one():
    assert markdown_table() in README, "README's settings table is stale: python -m cable_calibration.io.settings --markdown"


def test_readme_documents_every_setting():
    missing = [s.name for s in SCHEMA if f"| `{s.name}` |" not in README]
    assert not missing, f"settings missing from the README's parameter table: {missing}"


@pytest.mark.parametrize("name", sorted(DEFAULTS))
def test_bundled_params_file_holds_the_defaults(name):
    flat = read_params_file(ROOT / "config" / "paper_robot.yaml")
    assert name in flat, f"config/paper_robot.yaml does not set {name}"
    value, default = flat[name], DEFAULTS[name]
    if isinstance(default, float):
        assert isinstance(value, float) and value == pytest.approx(default, rel=1e-9, abs=1e-12)
    elif isinstance(default, list) and default and isinstance(default[0], float):
        assert value == pytest.approx(default, rel=1e-9, abs=1e-12)
    else:
        assert value == default


def test_bundled_params_file_sets_nothing_unknown():
    flat = read_params_file(ROOT / "config" / "paper_robot.yaml")
    assert sorted(set(flat) - set(DEFAULTS)) == []

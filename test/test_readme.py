from pathlib import Path

from cable_calibration.io.settings import SCHEMA

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_documents_every_setting():
    missing = [s.name for s in SCHEMA if f"`{s.name}`" not in README]
    assert not missing, f"settings missing from the README's parameter table: {missing}"

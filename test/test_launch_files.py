"""The launch files (no ``launch`` package here): each compiles, names executables the package
installs, and its default files exist for the bundled robots."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = sorted((ROOT / "launch").glob("*.launch.py"))


def _console_scripts() -> set[str]:
    setup = (ROOT / "setup.py").read_text()
    return set(re.findall(r'"([\w-]+) = cable_calibration[\w.]*:main"', setup))


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_a_launch_file_compiles_and_names_installed_executables(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    compile(tree, str(path), "exec")
    executables = [
        kw.value.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Node"
        for kw in node.keywords
        if kw.arg == "executable"
    ]
    assert executables and set(executables) <= _console_scripts()
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)


def test_the_closed_loop_starts_the_three_nodes():
    text = (ROOT / "launch" / "closed_loop.launch.py").read_text()
    started = set(re.findall(r'executable="(\w+)"', text))
    assert {"cable_robot_sim", "calibration_node", "cable_ik_controller"} <= started


@pytest.mark.parametrize("robot", ["paper_robot", "eight_cable_robot"])
def test_the_closed_loop_defaults_exist_for_each_bundled_robot(robot):
    # robot:=NAME makes the defaults config/NAME.yaml, bags/NAME_truth.yaml, config/tasks/NAME.yaml
    for relative in (f"config/{robot}.yaml", f"bags/{robot}_truth.yaml", f"config/tasks/{robot}.yaml"):
        assert (ROOT / relative).is_file(), relative

"""package.xml declares, by rosdep key, every module that loadshare_ros/ imports."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT

# import name -> rosdep key (ROS packages are their own key)
KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "pinocchio": "pinocchio",
    "coal": "coal",
    "example_robot_data": "example-robot-data",
    "osqp": "python3-osqp-pip",
    "rosbags": "python3-rosbags-pip",
    "open3d": "python3-open3d-pip",
    # rosbags' compression backends, installed with it
    "backports": "python3-rosbags-pip",
    "lz4": "python3-rosbags-pip",
}
TEST_ONLY = {"open3d"}  # the simulator and the benchmarks


def imported_modules() -> set[str]:
    names = set()
    for path in (ROOT / "loadshare_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"loadshare_ros", "__future__"}


def test_every_import_is_a_declared_dependency():
    root = ET.parse(ROOT / "package.xml").getroot()
    run = {e.text for e in root.iter("exec_depend")}
    test = {e.text for e in root.iter("test_depend")}
    for module in sorted(imported_modules()):
        key = KEYS.get(module, module)
        assert key in (test | run if module in TEST_ONLY else run), f"{module}: no <exec_depend>{key}"

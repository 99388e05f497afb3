"""package.xml declares every third-party module the installed code imports, by a rosdep key
that exists in rosdistro (looked up in ros/rosdistro rosdep/base.yaml, rosdep/python.yaml and
jazzy/distribution.yaml; see docs/bags.md); modules without a key have a pip step in README."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

ROSDEP_KEY = {
    # ROS 2 Jazzy packages (jazzy/distribution.yaml)
    "rclpy": "rclpy", "rcl_interfaces": "rcl_interfaces", "builtin_interfaces": "builtin_interfaces",
    "rosgraph_msgs": "rosgraph_msgs", "std_msgs": "std_msgs", "geometry_msgs": "geometry_msgs",
    "sensor_msgs": "sensor_msgs", "nav_msgs": "nav_msgs", "diagnostic_msgs": "diagnostic_msgs",
    "ament_index_python": "ament_index_python", "launch": "launch", "launch_ros": "launch_ros",
    "tf2_ros": "tf2_ros",  # geometry2; optional at run time (publish_tf), present on every Jazzy install
    # rosdep/python.yaml
    "numpy": "python3-numpy", "scipy": "python3-scipy", "numba": "python3-numba",
    "yaml": "python3-yaml", "matplotlib": "python3-matplotlib", "rosbags": "python3-rosbags-pip",
    "PIL": "python3-pil", "tqdm": "python3-tqdm",
}
PIP_ONLY = {"mcap": "mcap", "zstandard": "mcap", "distributed": "distributed"}
"""Module -> the README's pip package that provides it (no rosdep key exists)."""


def imported_top_level_modules() -> set[str]:
    found = set()
    for folder in ("rover_slip_loc", "rover_sim", "launch"):
        for path in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    found.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"rover_slip_loc", "rover_sim", "__future__"}


def test_every_runtime_import_is_declared() -> None:
    declared = {e.text for e in ET.parse(REPO / "package.xml").getroot().iter("exec_depend")}
    readme = (REPO / "README.md").read_text()
    for module in sorted(imported_top_level_modules()):
        if module in PIP_ONLY:
            assert f"pip install {PIP_ONLY[module]}" in readme, module
        else:
            assert module in ROSDEP_KEY, f"{module}: imported, but no rosdep key is known for it"
            assert ROSDEP_KEY[module] in declared, f"{module}: add <exec_depend>{ROSDEP_KEY[module]}"

"""ament_python package `rover_slip_loc` (Python packages `rover_slip_loc` and `rover_sim`).

Dependencies are declared in package.xml (for rosdep / colcon) and pinned for PyPI installs
in requirements.txt; `install_requires` stays empty so that a ROS install is not asked to
resolve the PyPI names of ROS packages.
"""
from __future__ import annotations

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rover_slip_loc"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["rover_slip_loc", "rover_slip_loc.*", "rover_sim", "rover_sim.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
        (f"share/{PACKAGE}/config/worlds", glob("config/worlds/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rover_slip_loc developers",
    maintainer_email="rover-slip-loc@example.org",
    description="Wheel-odometry/IMU rover localization with model-based slip correction",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "wheel_forces = rover_slip_loc.cli.wheel_forces:main",
            "bag_recorder = rover_slip_loc.ros.bag_recorder_entry:main",
            "bag_player = rover_slip_loc.ros.bag_player_entry:main",
            "reproduce = rover_sim.studies.reproduce:main",
            "localization_study = rover_sim.studies.localization_study:main",
            "localization_campaign = rover_sim.studies.localization_campaign:main",
            "model_demo = rover_sim.apps.model_demo:main",
            "slip_estimator = rover_slip_loc.ros.slip_estimator_entry:main",
            "simulator = rover_sim.apps.simulator_entry:main",
            "evaluate = rover_sim.apps.evaluate_cli:main",
            "demo = rover_sim.apps.demo:main",
            "orbital_map = rover_sim.world.orbital_map:main",
            "localization_sweep = rover_sim.studies.localization_sweep:main",
        ],
    },
)

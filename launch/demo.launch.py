"""The demo on a real ROS 2 Jazzy install: simulator -> slip_estimator -> bag_recorder.

    ros2 launch rover_slip_loc demo.launch.py [bag:=bags/demo] [seed:=1] [soil_error:=0.1]

Then evaluate the bag offline, with the soil error the estimator was given:
``ros2 run rover_slip_loc evaluate bags/demo --rerun --soil-error 0.1``.
The simulator waits for two subscriptions on joint_states and imu/data (the estimator and the
recorder) before it publishes, keeps at most 10 epochs unanswered by the estimator (nothing is
lost: docs/pipeline.md), and exits at the end of the traverse, which ends the launch; every
node then exits 0 on the launch's SIGINT. (The single-process ``demo`` executable does the
same without launch.) test/ros/test_multiprocess.py runs this arrangement as processes and
checks that this file starts the same executables with the same parameter names: keep them
in step.
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    params = os.path.join(get_package_share_directory("rover_slip_loc"), "config", "slip_estimator.yaml")
    bag = LaunchConfiguration("bag")
    simulator = Node(
        package="rover_slip_loc", executable="simulator", name="simulator", output="screen",
        parameters=[{"seed": LaunchConfiguration("seed"), "wait_for_subscribers": 2, "exit_at_end": True}],
    )
    return LaunchDescription([
        DeclareLaunchArgument("bag", default_value="bags/demo", description="bag directory to record"),
        DeclareLaunchArgument("seed", default_value="1", description="sensor noise seed"),
        DeclareLaunchArgument("soil_error", default_value="0.1", description="mis-modelling of the assumed soil (METHOD §7)"),
        Node(package="rover_slip_loc", executable="slip_estimator", name="slip_estimator", output="screen",
             parameters=[params, {"soil_error": LaunchConfiguration("soil_error"), "use_sim_time": True}]),
        Node(package="rover_slip_loc", executable="bag_recorder", name="bag_recorder", output="screen",
             parameters=[{"output": bag, "overwrite": True, "use_sim_time": True}]),
        simulator,
        # The traverse is over when the simulator exits: stop the recorder (it closes the bag).
        RegisterEventHandler(OnProcessExit(target_action=simulator, on_exit=[EmitEvent(event=Shutdown(reason="traverse done"))])),
    ])

"""slip_estimator alone, on a rover's own sensor streams (docs/pipeline.md, "Launching on a rover").

    ros2 launch rover_slip_loc slip_estimator.launch.py [joint_states_topic:=joint_states] [imu_topic:=imu/data] [use_sim_time:=false]

The stack this example is written for: ros2_control's ``joint_state_broadcaster`` publishing
``joint_states`` (reliable) with the URDF's joint names, the drive joints' cumulative wheel
angles and velocities, the steering joints' angles; an IMU driver publishing ``imu/data``
with SensorDataQoS (best effort) in frame ``imu_link``; both at their own rates (here 50 Hz and
200 Hz). The parameters are config/slip_estimator.yaml with the robot's own values on top (the
dict below wins): replace the joint names, the IMU frame and its mounting with your URDF's.
The topics are remapped by the launch arguments (a topic of another name, e.g. an IMU driver's
``imu/data_raw``: ``imu_topic:=imu/data_raw``). Not for the simulator, whose IMU is in
``base_link`` and whose joints have the default names: use demo.launch.py there.
test/test_launch.py reads this file (it is parsed, not run): keep it to the calls it knows.
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    params = os.path.join(get_package_share_directory("rover_slip_loc"), "config", "slip_estimator.yaml")
    robot = {
        # joint_state_broadcaster publishes the URDF's joint names: the six drive joints, then the
        # six steering joints, each in the wheel order 1L, 1R, 2L, 2R, 3L, 3R (front to rear,
        # left first). Other joints in the message (a mast, the bogies) are ignored.
        "drive_joints": ["front_left_wheel_joint", "front_right_wheel_joint", "middle_left_wheel_joint",
                         "middle_right_wheel_joint", "rear_left_wheel_joint", "rear_right_wheel_joint"],
        "steer_joints": ["front_left_steering_joint", "front_right_steering_joint", "middle_left_steering_joint",
                         "middle_right_steering_joint", "rear_left_steering_joint", "rear_right_steering_joint"],
        # The IMU driver's header.frame_id, and the rpy [deg] of the URDF joint base_link -> imu_link
        # (here: mounted with its x axis to base_link's left). Three floats: ROS refuses a mixed list.
        "imu_frame": "imu_link",
        "imu_rotation_rpy_deg": [0.0, 0.0, 90.0],
        # Per-topic reliability (these are the defaults, written out): joint_state_broadcaster
        # publishes reliable, an IMU driver SensorDataQoS (a reliable subscription would refuse it).
        "joint_states_qos": "reliable",
        "imu_qos": "best_effort",
        # A topic silent this long [s] (message time and arrival time) is timed out: a few message
        # intervals at 50 / 200 Hz (the default 150 s is for the simulator's 60 s contract).
        "sensor_timeout_s": 0.5,
        "use_sim_time": LaunchConfiguration("use_sim_time"),
    }
    return LaunchDescription([
        DeclareLaunchArgument("joint_states_topic", default_value="joint_states", description="the JointState topic to read"),
        DeclareLaunchArgument("imu_topic", default_value="imu/data", description="the Imu topic to read"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="true when replaying a bag with /clock"),
        Node(package="rover_slip_loc", executable="slip_estimator", name="slip_estimator", output="screen",
             parameters=[params, robot],
             remappings=[("joint_states", LaunchConfiguration("joint_states_topic")),
                         ("imu/data", LaunchConfiguration("imu_topic"))]),
    ])

"""rover_slip_loc: wheel-odometry/IMU rover localization with model-based slip correction.

Subpackages by concern, every import arrow pointing down: ``physics`` (the model) <- ``estimation``
(the estimators) <- ``ros`` (rclpy nodes); ``bags`` (rosbag2 MCAP) <- ``evaluation`` (offline
metrics); ``cli``. Only ``rover_slip_loc.ros`` imports rclpy; nothing here imports ``rover_sim``.
"""

"""rover_slip_loc: wheel-odometry/IMU rover localization with model-based slip correction.

The physics core (``config``, ``terramechanics``, ``rover_model``, ``steering``,
``quasi_static``, ``dynamics``) and the estimators are pure numpy/scipy; only the modules
under ``rover_slip_loc.nodes`` import rclpy.
"""

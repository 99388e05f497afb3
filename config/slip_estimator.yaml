# Parameters of the slip_estimator node (rover_slip_loc/ros/slip_estimator.py); the table they come
# from, with types, ranges and descriptions, is rover_slip_loc/estimation/parameters.py (SCHEMA):
# this file holds exactly its keys (a test checks). All are read once at start-up (read-only).
# Use: slip_estimator --ros-args --params-file config/slip_estimator.yaml
#      (evaluate BAG --rerun --params FILE reads and checks the same keys the same way).
# Values as ROS reads them (here and in -p NAME:=VALUE): 8.2e5, 1e-3, -1.0e7 are floats; an
# integer for a float parameter (soil_error: 0) is that float; a quoted '0.1' is a string.
# A bad value or file: one line naming it, exit code 2. Indent with spaces, not tabs.
slip_estimator:
  ros__parameters:
    # Assumed soil: a name from config/soils.yaml (cloddy, mixed, drift, hard, ...), or by_value
    # to use the eight soil_* values below.
    soil: drift
    # Relative mis-modelling of the assumed soil, in [-0.9, 0.9]: c*(1+e), phi*(1-e), rho*(1-e).
    # 0.0 = deploy with the soil you believe; 0.1 = the 10 % study of METHOD §7.
    soil_error: 0.0
    # Soil by value (used only with soil: by_value); the defaults are drift's.
    soil_c_pa: 530.0          # cohesion c [Pa], [0, 1e6]
    soil_phi_deg: 26.4        # internal friction angle [deg], [0.1, 89.9]
    soil_n: 1.0               # sinkage exponent [-], [0.01, 5]
    soil_kc: 1400.0           # cohesive modulus [N/m^(n+1)]; soil_kc / b + soil_kphi > 0 (b wheel width)
    soil_kphi: 820000.0       # frictional modulus [N/m^(n+2)]
    soil_kx_m: 0.016          # longitudinal shear deformation modulus Kx [m], [1e-5, 1]
    soil_ky_m: 0.016          # lateral shear deformation modulus Ky [m], [1e-5, 1]
    soil_rho_kgm3: 1150.0     # bulk density [kg/m^3], [1, 1e4]
    # Soil map (docs/soil_maps.md): a map_server-style YAML (mode: raw; the pixel value is a soil
    # class id) loaded at start-up; empty = none. A map may also arrive as nav_msgs/OccupancyGrid
    # on soil_map (transient-local, as map_server publishes); its class table (soil names and
    # confidences) does not travel in the message: soil_classes_yaml gives it (empty = the table
    # the map YAML names under `classes`). A map that does not load, a class id without a soil or
    # a map that does not cover the initial pose: one warning, the single soil above, a count in
    # /diagnostics (soil_maps_rejected).
    soil_map_yaml: ""
    soil_classes_yaml: ""
    # Known initial pose: east [m], north [m], heading from east counter-clockwise [deg].
    initial_x_m: 0.0
    initial_y_m: 0.0
    initial_heading_deg: 0.0
    # frame_id and child_frame_id of odometry/slip_corrected and odometry/wheel_imu, and of TF.
    odom_frame: odom
    base_frame: base_link
    # Broadcast odom -> base_link (like robot_localization); needs tf2_ros (any ROS install).
    publish_tf: true
    # Input subscriptions, per topic: joint_states reliable (ros2_control's joint_state_broadcaster
    # publishes reliable), imu/data best_effort (IMU drivers publish with SensorDataQoS; a
    # best-effort subscription also takes a reliable publisher, a reliable one refuses a
    # best-effort publisher). Each: reliable or best_effort.
    joint_states_qos: reliable
    imu_qos: best_effort
    # History depth per input: the whole traverse (661 epochs) fits in one burst.
    input_depth: 2000
    # The robot's joint names in joint_states (ros2_control's joint_state_broadcaster publishes the
    # URDF's): the six drive joints, then the six steering joints, each in the wheel order 1L, 1R,
    # 2L, 2R, 3L, 3R (front to rear, left before right). A message may list them in any order and
    # hold other joints (a mast, a passive bogie), which are ignored; a message without one of these
    # is rejected (missing_joint in /diagnostics). Six non-empty names each, all twelve distinct.
    drive_joints: [wheel_1L_drive, wheel_1R_drive, wheel_2L_drive, wheel_2R_drive, wheel_3L_drive, wheel_3R_drive]
    steer_joints: [wheel_1L_steer, wheel_1R_steer, wheel_2L_steer, wheel_2R_steer, wheel_3L_steer, wheel_3R_steer]
    # The frame_id imu/data must carry: a message in another frame is rejected (wrong_frame in
    # /diagnostics, the warning naming both frames). base_link is what the simulator publishes;
    # '' accepts any frame (then imu_rotation_rpy_deg is assumed right for whatever arrives).
    imu_frame: base_link
    # The IMU's fixed mounting: the rotation from imu_frame to base_link as [roll, pitch, yaw] [deg],
    # each in [-360, 360], applied about the fixed axes X, then Y, then Z (the rpy of the URDF joint
    # with parent base_link and child imu_frame). The gyro (its yaw rate is the z component of the
    # rotated angular velocity), the accelerometer and the orientation (heading of base_link) are
    # rotated into base_link. E.g. [180.0, 0.0, 0.0]: mounted upside down; [0.0, 0.0, 90.0]: its x
    # axis points to base_link's left. [0.0, 0.0, 0.0]: aligned with base_link. Write the three
    # alike ([0, 0, 90] or [0.0, 0.0, 90.0]): ROS refuses a list mixing integers and floats.
    imu_rotation_rpy_deg: [0.0, 0.0, 0.0]
    # The estimator's period [s] (METHOD 7; not the sensors' message rate): joint_states and
    # imu/data of any rate are integrated over periods ending at multiples of it (message time);
    # periods more than 1.5 of it apart count as lost epochs (WARN in /diagnostics, with the count).
    sample_period_s: 60.0
    # A gap of more than this many periods is not bridged with the stale rates: the pose is
    # held and its covariance grown by (v_max * gap)^2 (gaps_held in /diagnostics). A message this
    # far behind or ahead of its topic is a jump: dropped, unless the next one of its topic follows it.
    max_bridged_gap_periods: 5.0
    # A topic silent for longer than this [s] of message time while the other goes on is timed out
    # (WARN; the periods it misses are skipped). Must exceed its message interval: 60 s in the
    # simulator's 60 s contract; on a sensor-rate stack a few intervals, e.g. 1.0. (0, 1e6].
    sensor_timeout_s: 150.0
    # Messages up to this much [s] older than the newest of their topic are sorted in (0: taken in
    # arrival order); older ones are counted late. [0, 60].
    reorder_window_s: 0.0
    # Odometry at control rate [Hz of message time], [0, 1000]: between period closes the node
    # publishes odometry/slip_corrected (and TF) on incoming joint_states, the last estimate carried
    # over the open period's wheel increments with a growing covariance, at most this often;
    # 0: one output per period. The 60 s contract closes a period with every pair: nothing between.
    publish_rate_hz: 20.0
    # Interim updates [Hz of message time], [0, 100]: between closes, this often the estimate
    # published is the filter's update on the open period's means so far (their noise scaled to
    # their span; the filter's own state untouched), so its correction comes in steps of a second,
    # not all at the close (docs/pipeline.md, "Output"); 0: carried from the last close only.
    interim_update_rate_hz: 1.0
    # At most one input warning per this many seconds of wall time, [0, 3600]; counts in
    # /diagnostics are exact regardless.
    warn_throttle_s: 10.0
    # -- The filters (rover_slip_loc/estimation/estimators.py, docs/localization.md) ----------
    # Which IMU fields fuse (as robot_localization's imu0_config): the yaw rate yes; the
    # orientation's yaw as an absolute heading only if asked (the paper's rover has none; messages
    # with orientation_covariance[0] = -1 carry none either way).
    fuse_imu_yaw_rate: true         # slip correction fuses angular_velocity.z with the model's yaw rate
    fuse_imu_orientation: false     # true: the orientation's yaw is an absolute heading of sigma below
    heading_sigma_deg: 0.1          # [deg], [1e-4, 90]
    # The sensor noise the filters assume (METHOD §7; the paper sensor set's values):
    gyro_sigma_degps: 0.013         # white noise of the 60 s mean yaw rate [deg/s], [1e-6, 10]
    wheel_rim_sigma_mps: 0.0025     # wheel-rate noise as rim speed at 0.0779 rad/s, proportional to the rate [m/s], [0, 1]
    tilt_noise_deg: 0.1             # white tilt noise of the accelerometer, per axis [deg], [0, 10]
    tilt_drift_deg: 0.1             # amplitude of its slow drift [deg], [1e-6, 10] (an oscillating slope error in an unknown direction)
    tilt_drift_period_h: 6.0        # period of that drift [h], [1e-3, 1000]
    # The soil error the slip correction tolerates: 1-sigma, relative, per c, phi and rho, [1e-6, 0.9].
    soil_error_tolerance: 0.1
    # The commanded rim speed as a state (every estimator): the guidance holds its speed set point
    # (the rim speed constant) or moves it (the rim speed walks), a two-mode IMM.
    rim_speed_state: true           # false: each period's encoder rates as measured
    set_point_change_probability: 0.0001  # prior probability per period of held -> changing, [0, 1] (chosen on seeds < 1000)
    set_point_settle_probability: 0.1     # prior probability per period of changing -> held, [1e-6, 1]
    set_point_rate_mps2: 6.17e-6    # the guidance's largest rate of change of the set point [m/s^2], [0, 1]: a
                                    # proportional approach's Vd^2 / r (here (40 m/h)^2 / 20 m); set your guidance's
    # A gyro-bias state (constant prior plus random walk); off for the paper's gyro.
    gyro_bias_state: false
    gyro_bias_sigma_degph: 5.0      # prior sigma [deg/h], [1e-6, 1e4]
    gyro_bias_walk_degph_rth: 1.0   # random walk [deg/h per sqrt(h)], [0, 1e4]

# Parameters of the slip_estimator node (rover_slip_loc/ros/slip_estimator.py).
# Use: slip_estimator --ros-args --params-file config/slip_estimator.yaml
slip_estimator:
  ros__parameters:
    # Assumed soil: a name from config/soils.yaml (cloddy, mixed, drift, hard, ...).
    soil: drift
    # Relative mis-modelling of the assumed soil, in (-0.9, 0.9): c*(1+e), phi*(1-e), rho*(1-e).
    # 0.0 = deploy with the soil you believe; 0.1 = the 10 % study of METHOD §7.
    soil_error: 0.0
    # Soil by value (replaces `soil`): give ALL of the eight keys below or none of them
    # (a partial set is refused at start-up). Uncomment to use; the values are drift's.
    # soil_c_pa: 530.0          # cohesion c [Pa], [0, 1e6]
    # soil_phi_deg: 26.4        # internal friction angle [deg], [0.1, 89.9]
    # soil_n: 1.0               # sinkage exponent [-], [0.01, 5]
    # soil_kc: 1400.0           # cohesive modulus [N/m^(n+1)]
    # soil_kphi: 820000.0       # frictional modulus [N/m^(n+2)]
    # soil_kx_m: 0.016          # longitudinal shear deformation modulus Kx [m], [1e-5, 1]
    # soil_ky_m: 0.016          # lateral shear deformation modulus Ky [m], [1e-5, 1]
    # soil_rho_kgm3: 1150.0     # bulk density [kg/m^3], [1, 1e4]
    # Known initial pose: east [m], north [m], heading from east counter-clockwise [deg].
    initial_x_m: 0.0
    initial_y_m: 0.0
    initial_heading_deg: 0.0
    # frame_id and child_frame_id of odometry/slip_corrected and odometry/wheel_imu.
    odom_frame: odom
    base_frame: base_link
    # At most one input warning per this many seconds of wall time, [0, 3600]; counts in
    # /diagnostics are exact regardless.
    warn_throttle_s: 10.0
    # A backward jump of the stamps larger than this [s] (a looping bag) resets both
    # estimators to the initial pose; smaller backward steps are rejected as out of order.
    loop_reset_threshold_s: 600.0
    # Messages per topic waiting for their partner of the same stamp, [1, 1000].
    max_pending: 10
    # Set true when the stamps come from /clock (simulator or bag_player); the node stamps
    # its outputs with the measurement stamps either way.
    use_sim_time: true

# Sensor sets of the simulator and the localization study (rover_sim/world/sensors.py, METHOD §7).
# Pick one with `localization_study --sensors NAME` or the simulator's `sensor_set` parameter.
# Every key, its unit and its range (checked at load; a missing optional key takes the default):
#   wheel_rim_sigma_mps       each wheel's rate noise as rim speed [m/s] at 0.0779 rad/s,
#                             proportional to the rate, [0, 1]
#   yaw_rate_sigma_degps      white noise of the gyro's yaw rate averaged over 60 s [deg/s], [0, 10]
#   tilt_noise_deg            white noise of the tilt the accelerometer sees, per body axis (roll, pitch) [deg], [0, 10]
#   tilt_drift_deg            amplitude of its slow sinusoidal drift [deg], [0, 10]: on a plane a slope error
#                             along a world-fixed direction drawn per seed, on a terrain one per body axis
#   tilt_drift_period_h       period of that drift [h], (0, 1000]
#   heading_sigma_deg         absolute heading (sun sensor / star tracker class) noise [deg], (0, 90];
#                             null or absent = NO heading sensor (the paper's rover)
#   heading_period_s          one heading fix every this many seconds, (0, 1e6] (default 600)
#   gyro_bias_degph           constant gyro bias [deg/h], [-1000, 1000] (default 0: none)
#   gyro_bias_walk_degph_rth  random walk of the gyro bias [deg/h per sqrt(h)], [0, 1000] (default 0)
#   wheel_torque_sigma_nm     white noise of each drive wheel's torque sample [N m], [0, 100];
#                             null or absent = NO torque sensor (the paper's rover): joint_states
#                             then carry an empty effort list
#   wheel_torque_scale_error  1-sigma scale-factor error of each wheel's torque, one constant per
#                             wheel drawn per seed [-], [0, 0.5] (default 0)
#   commanded_rate_sigma_rel  the measurements carry the mean wheel rate the rover commanded over the
#                             period; the true rate follows it with this relative sigma [-], [0, 1];
#                             null or absent = no command (the paper's estimator does not have it)
#
# Sensor rate (METHOD §7, last bullet; rover_sim/world/sensors.py sample_sensor_streams, the simulator's
# joint_states_rate_hz / imu_rate_hz). Every sigma above is that of a 60 s PERIOD MEAN (T = 60 s,
# the estimator's period). A stream at f Hz draws per sample so that the period means keep them:
#   white noise: n samples (n = f T) of sigma s average to s / sqrt(n), so s = sigma sqrt(f T).
#     gyro:   s_gyro = yaw_rate_sigma sqrt(f T)      0.013 deg/s at 200 Hz -> 0.013 sqrt(12000) = 1.42 deg/s
#     tilt:   s_tilt = tilt_noise sqrt(f T)          0.1 deg at 200 Hz -> 11.0 deg per sample (the specific
#             force's white part; a period mean of the force recovers 0.1 deg; one sample does not)
#     wheel velocity field: s_rate = sigma_rate sqrt(f T), sigma_rate = (wheel_rim_sigma / R) |omega| / 0.0779
#             0.0175 rad/s at the nominal rate, 50 Hz -> 0.0175 sqrt(3000) = 0.96 rad/s
#   wheel angle (an encoder measures angle, and the period's mean rate is its increment / T): the
#     integral of the noisy velocity field, each sample's rate error n_i held over the interval dt_i
#     since the previous sample: angle_i = theta(t_i) + sum_{j<=i} n_j dt_j, a random walk. Over a
#     period the increment's error is sum n_j dt_j, of variance s_rate^2 sum dt_j^2 = s_rate^2 T / f
#     = sigma_rate^2 T^2, so the increment / T has sigma_rate, and the periods' errors are
#     independent (a white angle noise instead would correlate consecutive periods at -0.5).
#     Encoder ticks N per revolution (encoder_ticks_per_rev) round the angle to
#     q = 2 pi / N: + q^2 / 12 per sample, + q / (sqrt(6) T) on the period mean rate (4096 ticks:
#     1.0e-5 rad/s, against the 0.0175 rad/s of the rate noise).
#   stays what it is: the tilt drift (a sinusoid, evaluated at the sample time), the gyro bias and
#     its random walk (sigma sqrt(dt) per step, whatever dt), the heading fix sigma (one fix per
#     heading_period_s: the first sample of each), the torque scale factors, and the torque error,
#     which is held over each period (friction ripple and calibration that a 60 s mean does not
#     average out, see paper_torque: the sample's and the period mean's sigma are both
#     wheel_torque_sigma_nm).
#   paired with the 60 s epochs: for a seed, each period's mean of the white noises above (wheel
#     rate error, gyro, white tilt; and the torque error, the tilt drift's phase and the torque
#     scale factors) is the draw the 60 s epochs of the same seed carry for that period
#     (rover_sim/world/sensors.py epoch_noise): the samples are drawn white (sigma s) and then moved along
#     their hold weights so that the period's mean is that draw. That is the law of white samples
#     given their mean, the mean drawn from its own law, to O(1/n) per sample, so the sigmas above
#     hold; the same seed at any rate is then a paired comparison with the 60 s contract.
#     The gyro bias walk and the heading fixes are not paired (drawn at the samples' own times).

# The paper's sensors (§4.2), the default everywhere: wheel rates, steering, gyro, accelerometer.
paper:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: null

# paper + a sun-sensor-class absolute heading: 0.1 deg, one fix every 10 minutes (our choice).
paper_heading:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: 0.1
  heading_period_s: 600.0

# paper + a gyro bias of 5 deg/h that walks by 1 deg/h per sqrt(h) (our choice of walk).
paper_gyro_bias:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: null
  gyro_bias_degph: 5.0
  gyro_bias_walk_degph_rth: 1.0

# paper + the commanded wheel rate as an input (the rover's own locomotion software knows it): the
# period's mean wheel rate follows the command to 1 % (our choice of motor tracking error). Not the
# paper's sensor set: the paper's acceptance numbers are for `paper`.
paper_commanded_rate:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: null
  commanded_rate_sigma_rel: 0.01

# What main's study used before issue 10: a 0.1 deg heading at every 60 s sample (not the paper's).
reference_heading_every_sample:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: 0.1
  heading_period_s: 60.0

# paper + each drive wheel's torque about its axle (motor-current class), published as
# JointState.effort [N m], positive driving forwards. Range (wheel_forces, static load): the level
# reference traverse needs 2.20 N m per wheel, a steady 15 deg climb 9.3 N m; the most the soil
# can take, |T| at slip +1 / -1, is 13.7 / 14.7 N m on drift and 19.3 / 21.3 N m on cloddy: full
# scale +-25 N m at the wheel. A torque inferred from motor current, T = N eta k_t I (gear ratio,
# gear efficiency, torque constant), carries the current sensor's noise (~0.5 % of full scale)
# and the gear train's friction ripple (~1 % of rated torque), which a 60 s mean does not average
# out: sqrt(0.5^2 + 1^2) = 1.1 % of full scale, 0.28, rounded to 0.3 N m. The scale factor N eta k_t varies from wheel to wheel and with
# temperature (k_t of NdFeB magnets ~ -0.1 %/K, the gear lubricant's viscosity): 3 % left after a
# ground calibration. Both our choice (no rover datasheet); see docs/localization.md.
paper_torque:
  wheel_rim_sigma_mps: 0.0025
  yaw_rate_sigma_degps: 0.013
  tilt_noise_deg: 0.1
  tilt_drift_deg: 0.1
  tilt_drift_period_h: 6.0
  heading_sigma_deg: null
  wheel_torque_sigma_nm: 0.3
  wheel_torque_scale_error: 0.03

# A template for your own run, not part of the paper's set: `reproduce` with any of --soil S,
# --slope-deg D, --steer-deg A (and --hours H), without --scenario, runs this file with those
# keys replaced (--hours alone shortens the paper's set instead).
# Edit it, or copy it to a new name and run `reproduce --scenario NEW_NAME`.
kind: drive                 # drive: one simulated run (others: trafficability; unknown kinds are ignored)
description: "template for a user's own run (overrides without --scenario apply here)"  # one line shown by `reproduce --list`
soil: cloddy                # a soil name of config/soils.yaml
slope_deg: 15.0             # inclination i of the plane [deg], in [0, 45]; the plane rises towards world +Y
steering:                   # all-wheel Ackermann steering about one turn centre (METHOD §4)
  mode: front_rear          # front: front axle only (turn centre on the rear-axle line) | front_rear: front and rear, opposite
  steer_deg: 4.0            # bicycle steering angle delta [deg], in [-30, 30], positive turns left
speed_control:              # how the wheel rate Omega is set (METHOD §5)
  mode: pd                  # pd: the PD speed loop of Eqs. 12–13 at its fixed point | open_loop: constant wheel rate
  target_speed_mh: 40.0     # desired speed Vd [m/h], in (v_min_mh, v_max]
  v_min_mh: 3.6             # lower hold of the commanded speed Vbar = Omega R [m/h], in (0, v_max): the wheels never lock
duration_h: 1.0             # simulated time [h], in (0, 100]
control_period_s: 60.0      # inputs held constant (zero-order hold) over this period [s], in (0, 3600]
initial_pose:               # pose of the centre of mass at t = 0
  x_m: 0.0                  # initial X (east) of the centre of mass [m]
  y_m: 0.0                  # initial Y (north, up the slope) [m]
  heading_deg: 90.0         # initial heading psi0 [deg] from +X counter-clockwise, in [-360, 360]: 90 = straight uphill
initial_speed_mh: 40.0      # initial forward speed u0 [m/h], in [0, v_max]; used by the stiff model (the
                            # quasi-static simulator starts on the force balance, reached in milliseconds)
kinematic_reference: false  # true: also run the kinematic bicycle model and report dynamic minus kinematic

# METHOD §6 scenario 2 (paper §3, Figs. 5–9): a 10 deg slope of cloddy soil, front and rear wheels
# steered by opposite 4 deg (a 9.65 m turn), PD speed control towards Vd = 40 m/h, starting uphill.
kind: drive                 # drive: one simulated run (others: trafficability; unknown kinds are ignored)
description: "10 deg slope, cloddy soil, front and rear at 4 deg, PD speed control Vd = 40 m/h, 3 h"  # one line shown by `reproduce --list`
soil: cloddy                # a soil name of config/soils.yaml
slope_deg: 10.0             # inclination i of the plane [deg], in [0, 45]; the plane rises towards world +Y
vehicle_model: paper        # paper: one wheel rate for all six, one slip against the rover's speed (Eq. 5, the
                            # default) | per_wheel: per-wheel slip, electronic differential (docs/traversability.md)
steering:                   # the steered axles turn about one centre (METHOD §4); the others stay at 0
  mode: front_rear          # turn centre: front (on the rear-axle line) | front_rear (midway between front and rear)
  steered_axles: front_rear  # front_rear: the mode's own axles, middle at 0 | all: six-wheel Ackermann (per_wheel only)
  pair_angles: ackermann    # ackermann: inner and outer angles about the turn centre | equal: both at the bicycle angle
  steer_deg: 4.0            # bicycle steering angle delta [deg], in [-30, 30], positive turns left (R_turn = (L/2) / tan delta)
speed_control:              # how the wheel rate Omega is set (METHOD §5)
  mode: pd                  # pd: the PD speed loop of Eqs. 12–13 at its fixed point | open_loop: constant wheel rate
  target_speed_mh: 40.0     # desired speed Vd [m/h], in (v_min_mh, v_max]
  v_min_mh: 3.6             # lower hold of the commanded speed Vbar = Omega R [m/h], in (0, v_max): the wheels never lock
duration_h: 3.0             # simulated time [h], in (0, 100]
control_period_s: 60.0      # inputs held constant (zero-order hold) over this period [s], in (0, 3600]
initial_pose:               # pose of the centre of mass at t = 0
  x_m: 0.0                  # initial X (east) of the centre of mass [m]
  y_m: 0.0                  # initial Y (north, up the slope) [m]
  heading_deg: 90.0         # initial heading psi0 [deg] from +X counter-clockwise, in [-360, 360]: 90 = straight uphill
initial_speed_mh: 40.0      # initial forward speed u0 [m/h], in [0, v_max]; used by the stiff model (the
                            # quasi-static simulator starts on the force balance, reached in milliseconds)
kinematic_reference: false  # true: also run the kinematic bicycle model and report dynamic minus kinematic

# METHOD §6 scenario 1 (paper §3, Figs. 3–4): kinematic against dynamic loop on flat cloddy soil.
# The dynamic model drives with its front wheels steered at a constant angle and a constant
# (open-loop) wheel rate; `reproduce` compares it with the kinematic bicycle model driven at the
# same commanded speed and reports dX, dY, dpsi (dynamic minus kinematic) at the end.
kind: drive                 # drive: one simulated run (others: trafficability; unknown kinds are ignored)
description: "flat cloddy soil, front wheels at 2 deg, open loop at v_c = 40 m/h: dynamic vs kinematic loop"  # one line shown by `reproduce --list`
soil: cloddy                # a soil name of config/soils.yaml
slope_deg: 0.0              # inclination i of the plane [deg], in [0, 45]; the plane rises towards world +Y
vehicle_model: paper        # paper: one wheel rate for all six, one slip against the rover's speed (Eq. 5, the
                            # default) | per_wheel: per-wheel slip, electronic differential (docs/traversability.md)
steering:                   # the steered axles turn about one centre (METHOD §4); the others stay at 0
  mode: front               # turn centre: front (on the rear-axle line) | front_rear (midway between front and rear)
  steered_axles: front       # front: the mode's own axles, middle at 0 | all: six-wheel Ackermann (per_wheel only)
  pair_angles: ackermann    # ackermann: inner and outer angles about the turn centre | equal: both at the bicycle angle
  steer_deg: 2.0            # bicycle steering angle delta [deg], in [-30, 30], positive turns left (R_turn = L / tan delta = 38.66 m)
speed_control:              # how the wheel rate Omega is set (METHOD §5)
  mode: open_loop           # open_loop: constant wheel rate | pd: the PD speed loop of Eqs. 12–13
  commanded_speed_mh: 40.0  # commanded speed Vbar = Omega R [m/h], in (0, v_max]: Omega = Vbar / R, the nominal speed v_c
duration_h: 5.5             # simulated time [h], in (0, 100]; about 0.9 of a loop (2 pi 38.66 m at 40 m/h: 6.1 h)
control_period_s: 60.0      # inputs held constant (zero-order hold) over this period [s], in (0, 3600]
initial_pose:               # pose of the centre of mass at t = 0
  x_m: 0.0                  # initial X (east) of the centre of mass [m]
  y_m: 0.0                  # initial Y (north, up the slope) [m]
  heading_deg: 90.0         # initial heading psi0 [deg] from +X counter-clockwise, in [-360, 360]: 90 = north
initial_speed_mh: 40.0      # initial forward speed u0 [m/h], in [0, v_max]; used by the stiff model (the
                            # quasi-static simulator starts on the force balance, reached in milliseconds)
kinematic_reference: true   # also run the kinematic bicycle model and report dynamic minus kinematic

# METHOD §6 scenario 4 (paper §4.1): the reference traverse of the localization study.
# Ground truth for the estimators; run by `localization_study` and by the `simulator` node.
kind: traverse              # traverse: a guided drive to a target among hazards (rover_sim/world/traverse.py)
description: "drift soil, hazards from a fixed seed, from (0, 0) to (100, 350) m"
soil: drift                 # a soil name of config/soils.yaml
slope_deg: 0.0              # inclination i of the plane [deg], in [0, 30]; rises towards +Y. Our choice:
                            # level ground (METHOD gives none); the estimator still sees the slope error
vehicle_model: paper        # the truth's vehicle model: paper (one wheel rate, slip against the rover's speed) |
                            # per_wheel; `localization_study --truth-model` and the simulator's truth_model override it
steering:                   # every phase steers the front and rear pairs by opposite angles (METHOD §6.4:
                            # front_rear, middle wheels at 0); the steer angles below are bicycle angles
  mode: front_rear          # turn centre: front (on the rear-axle line) | front_rear (midway between front and rear)
  steered_axles: front_rear # the mode's own axles | all: six-wheel Ackermann (per_wheel only)
  pair_angles: ackermann    # ackermann: inner and outer angles about the turn centre | equal: both at the bicycle angle
start: {x_m: 0.0, y_m: 0.0, heading_deg: 0.0}   # initial pose of the centre of mass; heading from +X (east), CCW
target: {x_m: 100.0, y_m: 350.0}                # where the traverse ends [m]
target_speed_mh: 40.0       # Vd = 0.4 v_max [m/h], > 0: the speed loop's set point (keep it in (v_min_mh, v_max])
v_min_mh: 3.6               # lower hold of the commanded speed [m/h], > 0: the wheels never lock
first_leg_m: 22.65          # length of the first straight leg along the initial heading, tracked with Eq. 14 [m] (> 0)
turn_steer_deg: 1.0         # constant (bicycle) steer of the turn [deg], in (0, 30]; the turn ends once the
                            # rover heads at the target, then it drives with 0 deg steer
approach_radius_m: 20.0     # within this distance of the target: proportional steering and speed [m] (> 0)
approach_steer_gain: 1.0    # steer per heading error to the target in the approach [rad/rad] (> 0)
arrival_tolerance_m: 0.5    # the traverse ends within this distance of the target [m] (> 0)
max_steer_deg: 20.0         # steering limit of every controller [deg], in (0, 45]
control_period_s: 60.0      # controls held over this period (zero-order hold) = the sensor period [s] (> 0)
max_duration_h: 20.0        # give up after this long [h] (> 0)
hazards:
  seed: 2021                # numpy default_rng seed of the hazard field (recorded in results)
  count: 80                 # hazards drawn before those too close to the route are removed (>= 0)
  radius_m: [0.5, 3.0]      # radius range [low, high] of a hazard (rock or crater) [m], drawn uniformly
  area_m: [-30.0, 140.0, -30.0, 380.0]  # x_min, x_max, y_min, y_max of the field [m]
  clearance_m: 4.0          # hazards closer than this (edge to route) to the planned route are removed [m] (>= 0)
  rover_half_width_m: 0.7   # half the rover's width [m] (>= 0): the truth path touches a hazard closer than this

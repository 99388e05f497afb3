# Issue 13 terrain world "rolling": gentle hills up to 8 deg in every direction, soil patches
# Loaded by rover_sim/world/worlds.py (`load_world("rolling")`); simulated by rover_sim/world/world_traverse.py;
# `localization_study --world rolling`. Units in the key names; every random part comes from `seed`.
kind: world                 # world: a soil-class grid, a smooth height field and a route (rover_sim/world/worlds.py)
description: "rolling hills (max 8 deg), patches; 397 m north then north-east then north"
seed: 1302                 # integer in [0, 2^32): numpy seed of the soil patches, the hills and the hazards (recorded in results)
area_m: [-60.0, 160.0, -40.0, 400.0]   # x_min, x_max, y_min, y_max of the grid [m] (x east, y north); start and waypoints inside
cell_size_m: 2.0            # side of a soil-grid cell [m], in [0.25, 20]; row 0 of the grid is its south edge
soil:
  classes: [drift, mixed, cloddy]   # soil names of config/soils.yaml; a cell's class id is the position here (0, 1, 2)
  area_fractions: [0.30, 0.40, 0.30]   # share of the grid each class covers, > 0, summing to 1; the classes are bands of one
                                    # smoothed random field, so class 1 (mixed) lies between 0 (drift) and 2 (cloddy)
  patch_scale_m: 10.0       # Gaussian smoothing length of that random field [m], in (0, 1000]: patches of ~4x this
terrain:
  max_slope_deg: 8.0         # the steepest slope of the height field over the whole grid [deg], in [0, 25]; 0 = flat
  modes: 8                  # number of Fourier modes h = sum a cos(k.p + phase) (integer in [1, 64])
  wavelength_m: [100.0, 300.0]   # range [low, high] of their wavelengths [m], drawn uniformly
  gradient_azimuth_deg: [0.0, 180.0]   # range of the azimuth of their wave vectors [deg from +X, CCW]: the directions
                                     # in which each mode's slope rises and falls, drawn uniformly
start: {x_m: 0.0, y_m: 0.0, heading_deg: 90.0}   # initial pose of the centre of mass; heading from +X (east), CCW
waypoints_m: [[0.0, 120.0], [90.0, 210.0], [90.0, 360.0]]   # [x, y] [m] in order after the start; the last is the target
vehicle_model: paper        # the truth's vehicle model: paper (one wheel rate, slip against the rover's speed) | per_wheel
steering:                   # as the reference traverse: front and rear pairs steered by opposite angles (METHOD §4)
  mode: front_rear          # turn centre: front (on the rear-axle line) | front_rear (midway between front and rear)
  steered_axles: front_rear # the mode's own axles | all: six-wheel Ackermann (per_wheel only)
  pair_angles: ackermann    # ackermann: inner and outer angles about the turn centre | equal: both at the bicycle angle
guidance:                   # rover_sim/world/world_traverse.py: Eq. 14 on every leg, then a proportional approach
  target_speed_mh: 40.0     # Vd [m/h], > 0: open-loop wheel rate Omega = Vd / R (no feedback on the true speed)
  v_min_mh: 3.6             # slowest commanded speed of the final approach [m/h], in (0, target_speed_mh]
  waypoint_radius_m: 3.0    # a leg ends within this distance of its waypoint, or once the rover is past the
                            # perpendicular to the leg through the waypoint [m] (> 0)
  approach_radius_m: 20.0   # within this distance of the target: steer at it, speed in proportion to the distance [m] (> 0)
  approach_steer_gain: 1.0  # steer per heading error to the target in the approach [rad/rad] (> 0)
  arrival_tolerance_m: 0.5  # the traverse ends within this distance of the target [m] (> 0)
  line_gain_distance_radpm: 0.03   # Eq. 14's Kd [rad/m], > 0. Not the paper's 0.08 with Kh 0.02: under the 60 s hold
  line_gain_heading: 0.2            # Eq. 14's Kh [rad/rad], > 0.  those oscillate with a growing amplitude on level
                                    # ground (test/sim/world/test_world_traverse.py); these settle a 2 m offset in ~20 min
  max_steer_deg: 20.0       # bicycle steering limit [deg], in (0, 30]
  control_period_s: 60.0    # controls held over this period = the sensor period [s], in (0, 3600]
  max_duration_h: 20.0      # give up after this long [h], in (0, 100]
hazards:                    # optional (absent or null: none): circles drawn uniformly over the grid, cleared around the route
  count: 40                 # hazards drawn before those too close to the planned route are removed (integer >= 0)
  radius_m: [0.5, 3.0]      # radius range [low, high] of a hazard (rock or crater) [m], drawn uniformly
  clearance_m: 4.0          # hazards closer than this (edge to the start-waypoints polyline) are removed [m] (>= 0)
  rover_half_width_m: 0.7   # half the rover's width [m] (>= 0): the truth path touches a hazard closer than this

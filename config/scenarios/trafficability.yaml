# METHOD §6 scenario 3 (paper §3): the trafficability limit of each soil, the steepest slope on
# which the rover, driving straight uphill under the speed loop, keeps a steady slip below a
# threshold. Found by bisection on the slope with the quasi-static solver: at each slope the speed
# loop's fixed point (Vbar such that V = Vd) is solved; if Vbar would exceed v_max it is held
# there and the slip at v_max counts; where no force balance with forward motion exists the rover
# slides back: that slope is untrafficable.
kind: trafficability        # trafficability: the limit-slope study (others: drive; unknown kinds are ignored)
description: "steepest straight-uphill slope of each soil with steady slip below 0.9 (bisection)"  # one line shown by `reproduce --list`
vehicle_model: paper        # paper | per_wheel (straight uphill the two coincide)
soils: [cloddy, mixed, drift]   # soil names of config/soils.yaml, at least one
slip_threshold: 0.9         # steady slip s [-] at or above which a slope is untrafficable, in (0, 1)
target_speed_mh: 40.0       # desired speed Vd of the speed loop [m/h], in (v_min_mh, v_max]
v_min_mh: 3.6               # lower hold of the commanded speed [m/h], in (0, v_max)
slope_range_deg: [0.0, 45.0]  # bisection bracket [low, high] of the slope [deg], 0 <= low < high < 60
tolerance_deg: 0.01         # bisection stops when the bracket is narrower than this [deg], in (0, 1]
sweep_step_deg: 1.0         # step of the slip-versus-slope curve drawn in the figure [deg], in (0, 10]

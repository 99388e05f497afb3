"""`model_demo`: a first look at the model — a wheel-force table and a short drive on each soil.

    model_demo [--soil drift] [--hours 1]
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from rover_slip_loc.physics.config import MH, load_rover, load_soil, load_soils
from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.rover_model import RoverModel
from rover_slip_loc.physics.steering import front_turn


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="model_demo", description=__doc__.splitlines()[0])
    parser.add_argument("--soil", default="drift", help="soil of the force table (default drift)")
    parser.add_argument("--hours", type=float, default=1.0, help="length of the short drive [h] (default 1)")
    parser.add_argument("--slope-deg", type=float, default=10.0, help="slope of the short drive [deg] (default 10)")
    args = parser.parse_args(argv)
    try:
        soil = load_soil(args.soil)
    except ConfigError as exc:
        parser.error(str(exc))
    if not 0.0 < args.hours <= 24.0:
        parser.error(f"--hours {args.hours}: allowed range is (0, 24]")
    if not 0.0 <= args.slope_deg <= 30.0:
        parser.error(f"--slope-deg {args.slope_deg}: allowed range is [0, 30]")

    from rover_sim.world.controllers import Command
    from rover_sim.world.runner import simulate

    rover = load_rover()
    load = rover.static_wheel_load()
    model = RoverModel(rover, soil)
    slips = np.array([0.0, 0.05, 0.1, 0.2, 0.5, 0.9])
    print(f"Wheel forces on {soil.name} soil, load {load:.1f} N (m g / 6 on Mars), sideslip 0 and 5 deg (Eqs. 1-9)")
    print(f"{'slip':>6} {'sideslip [deg]':>15} {'theta0 [deg]':>13} {'sinkage [mm]':>13} {'Fx [N]':>9} {'Fy [N]':>9} {'Mz [N m]':>9}")
    for alpha_deg in (0.0, 5.0):
        sol = model.contact.solve(load, slips, math.radians(alpha_deg))
        for k, s in enumerate(slips):
            print(f"{s:>6.2f} {alpha_deg:>15.1f} {math.degrees(sol.theta0[k]):>13.2f} {1e3 * sol.sinkage[k]:>13.2f} "
                  f"{sol.fx[k]:>9.2f} {sol.fy[k]:>9.2f} {sol.mz[k]:>9.3f}")
    slope = math.radians(args.slope_deg)
    print(f"\nA {args.hours:g} h drive straight up a {args.slope_deg:g} deg slope at Vd = 40 m/h (PD speed loop, Eqs. 12-13):")
    print(f"{'soil':>8} {'distance [m]':>13} {'mean slip':>10} {'commanded [m/h]':>16} {'speed [m/h]':>12}")
    for name, each in load_soils().items():
        tr = simulate(RoverModel(rover, each), slope, (0.0, 0.0, math.pi / 2), args.hours * 3600.0,
                      lambda t, x, y, psi: Command(front_turn(rover, 0.0), target_speed=40 * MH))
        print(f"{name:>8} {tr.distance:>13.2f} {tr.slip.mean():>10.3f} {tr.commanded_speed.max() / MH:>16.1f} {tr.speed.mean() / MH:>12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

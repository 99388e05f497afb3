"""Random traverse routes from a recorded seed (issue 20, item 1; docs/localization.md, "Routes").

:func:`draw_route` draws, from ``numpy.random.default_rng(seed)`` and in this order:

1. ``distance_m``: the target's distance from the start, uniform in :data:`DISTANCE_M`;
2. ``bearing_deg``: the target's bearing from the start (from +X = east, CCW), uniform in [0, 360);
3. ``turn_angle_deg``: the heading change of the planned turn, uniform in :data:`TURN_ANGLE_DEG`;
4. ``turn_steer_deg``: the turn's constant bicycle steer, uniform in :data:`TURN_STEER_DEG`;
5. ``first_leg_m``: the first straight leg, uniform in :data:`FIRST_LEG_M`;
6. ``target_speed_mh``: the speed loop's set point Vd, uniform in :data:`SPEED_FRACTION` of the
   rover's ``v_max`` (config/rover_exomars.yaml);
7. ``soil``: one of the soils of paper Table 2 (:data:`TABLE2_SOILS`), equally likely;
8. ``soil_error``: a relative soil mis-modelling magnitude, uniform in :data:`SOIL_ERROR`, recorded
   for the study (its ``--soil-error``); it does not change the truth;
9. ``hazard_seed``: the hazard field's seed, an integer in [0, 2^31).

Every value is rounded when drawn to the decimals it is written with (:data:`DECIMALS`), so the
route's file says exactly what was drawn. The guidance is the reference traverse's
(:mod:`rover_sim.world.traverse`): a first leg along the initial heading, a constant left steer
until the rover heads at the target, straight, a proportional approach. The turn is always to
the left (``turn_steer_deg`` > 0), so the initial heading follows from the draws: it is the one
whose planned route (first leg, the no-slip arc of radius ``hypot(1/kappa, x_c)``, as
:func:`~rover_sim.world.traverse.planned_route` draws it, then straight) turns by
``turn_angle_deg`` and ends at the target. Every other key (slope, vehicle model, steering, v_min,
approach, tolerances, steering limit, control period, hazard radii and the rover's half width) is
copied from ``config/scenarios/reference_traverse.yaml``.

The hazard field covers the planned route's bounding box (start and target included) widened by
:data:`HAZARD_MARGIN_M` and rounded out to whole metres; its count is the reference traverse's
hazard density (count over area) times that area, rounded. The hazards themselves are drawn and
cleared around the planned route by :func:`~rover_sim.world.traverse.run_traverse` when the route
is run, exactly as for the reference (:func:`~rover_sim.world.traverse.make_hazards`), with a
clearance of the reference's ``clearance_m`` plus the straight leg's worst drift
(:func:`hazard_clearance`): the guidance ends the turn at a control update, so the heading may
overshoot the target's bearing by one control period's yaw, and the 0 deg straight leg then
carries that error until the approach (which is most of how far a truth path leaves its planned
route), so the truth path stays clear of the hazards.
``max_duration_h`` is :data:`DURATION_FACTOR` times the guidance's duration on the planned route
(:func:`guidance_duration`), rounded up to whole hours.

A route is written (:func:`write_route`) as a ``kind: traverse`` scenario with every key of the
reference traverse, which :meth:`TraverseConfig.load <rover_sim.world.traverse.TraverseConfig.load>`
reads unchanged, plus a ``route`` section recording the seed and the draws. The CLI:
``python -m rover_sim.world.routes --seed S --out FILE``.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from rover_slip_loc.errors import ConfigError, RoverSlipLocError
from rover_slip_loc.physics.config import MH, Rover, load_rover, load_soils, load_yaml
from rover_slip_loc.resources import config_path
from rover_sim.world.traverse import TraverseConfig, planned_route

PROG = "python -m rover_sim.world.routes"
EXIT_USAGE = 2
GENERATOR = "rover_sim.world.routes"

DISTANCE_M = (200.0, 600.0)  # the target's distance from the start [m] (issue 20)
TURN_ANGLE_DEG = (20.0, 120.0)  # heading change of the planned (left) turn [deg]: a real turn, well inside planned_route's half circle
TURN_STEER_DEG = (0.5, 2.0)  # constant bicycle steer of the turn [deg]: the reference's 1 deg halved and doubled, within the steering limit
FIRST_LEG_M = (10.0, 50.0)  # the first straight leg [m] (the reference's is 22.65 m)
SPEED_FRACTION = (0.2, 0.6)  # Vd / v_max: around the reference's 0.4 v_max; the rim speed Vd / (1 - s) stays below v_max for slips s < 0.4
TABLE2_SOILS = ("cloddy", "mixed", "drift")  # paper Table 2 (config/soils.yaml names; its "hard" is not Table 2)
SOIL_ERROR = (0.0, 0.2)  # relative soil mis-modelling magnitude the study may assume (METHOD 7's is 0.1)
HAZARD_SEED_BOUND = 2**31  # hazard seeds are drawn in [0, this)
HAZARD_MARGIN_M = 30.0  # the hazard field extends this far beyond the planned route's bounding box [m]
DURATION_FACTOR = 2.0  # max_duration_h: this times the guidance's duration on the planned route
COMMENT_COLUMN = 28  # where the file's inline comments start (as in reference_traverse.yaml); 3 spaces after a longer line
START = (0.0, 0.0)  # every route starts at the origin [m]
DECIMALS = {"distance_m": 2, "bearing_deg": 2, "turn_angle_deg": 2, "turn_steer_deg": 2, "first_leg_m": 2,
            "target_speed_mh": 1, "soil_error": 3, "heading_deg": 3, "target_m": 2}
"""Decimals each value is rounded to when drawn (or derived) and written with."""


@dataclass(frozen=True)
class RouteSpec:
    """One generated route: the seed, the drawn values and what follows from them (see the
    module doc). Units in the names; ``heading_deg`` and ``target_m`` follow from the draws and
    the guidance, ``hazard_area_m`` (x_min, x_max, y_min, y_max), ``hazard_count`` and
    ``hazard_clearance_m`` (:func:`hazard_clearance`) from the planned route, ``max_duration_h``
    from the guidance's duration."""

    seed: int
    distance_m: float
    bearing_deg: float
    turn_angle_deg: float
    turn_steer_deg: float
    first_leg_m: float
    target_speed_mh: float
    soil: str
    soil_error: float
    hazard_seed: int
    heading_deg: float
    target_m: tuple[float, float]
    hazard_count: int
    hazard_area_m: tuple[float, float, float, float]
    hazard_clearance_m: float
    max_duration_h: float


@lru_cache(maxsize=1)
def reference_keys() -> dict[str, Any]:
    """The raw keys of ``config/scenarios/reference_traverse.yaml`` (every key a route copies)."""
    return load_yaml(config_path("scenarios", "reference_traverse.yaml"))


def reference_hazard_density() -> float:
    """The reference traverse's hazards per square metre: its count over its field's area [1/m^2]."""
    h = reference_keys()["hazards"]
    x_min, x_max, y_min, y_max = h["area_m"]
    return float(h["count"]) / ((x_max - x_min) * (y_max - y_min))


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], key: str) -> float:
    return round(float(rng.uniform(*bounds)), DECIMALS[key])


def turn_radius(rover: Rover, steer_deg: float) -> float:
    """The centre of mass's no-slip turn radius [m] at the reference's steering and bicycle steer
    ``steer_deg`` [deg]: ``hypot(1/kappa, x_c)``, as :func:`planned_route` uses it."""
    cfg = TraverseConfig.from_mapping(reference_keys(), "reference_traverse")
    steer = cfg.turn(rover, math.radians(steer_deg))
    return math.hypot(1.0 / steer.curvature, steer.centre_x)


def initial_heading(distance: float, bearing: float, turn_angle: float, radius: float, first_leg: float) -> float:
    """The initial heading [rad] of a planned route from the origin (first leg ``first_leg`` [m],
    a left arc of ``radius`` [m] through ``turn_angle`` [rad], then straight) that ends at the target
    ``distance`` [m] away at ``bearing`` [rad]. In the start's frame the turn ends at
    ``Q = (l + r sin a, r (1 - cos a))`` heading ``u = (cos a, sin a)``; the straight leg's length
    ``s >= 0`` solves ``|Q + s u| = distance``; the heading is the bearing minus that of ``Q + s u``.
    A ConfigError when the turn ends farther from the start than the target (no such ``s``)."""
    qx, qy = first_leg + radius * math.sin(turn_angle), radius * (1.0 - math.cos(turn_angle))
    ux, uy = math.cos(turn_angle), math.sin(turn_angle)
    qu = qx * ux + qy * uy
    disc = qu * qu - (qx * qx + qy * qy) + distance * distance
    s = -qu + math.sqrt(disc) if disc >= 0.0 else -1.0
    if s < 0.0:
        raise ConfigError(f"target {distance:g} m from the start: the turn (radius {radius:g} m after a {first_leg:g} m leg) ends "
                          f"{math.hypot(qx, qy):.1f} m from the start; allowed are targets farther than that")
    return bearing - math.atan2(qy + s * uy, qx + s * ux)


def guidance_duration(length: float, target_speed: float, v_min: float, approach_radius: float, arrival_tolerance: float) -> float:
    """The guidance's duration [s] on a route of ``length`` [m]: at Vd up to the approach radius
    ``r_a``; then ``v = Vd d / r_a`` (d falls exponentially) for ``(r_a / Vd) ln(Vd / v_min)``
    until v reaches v_min at ``d = r_a v_min / Vd``; the rest at v_min down to the arrival
    tolerance (test/sim/world/test_traverse.py checks this against the reference's run)."""
    vd, ra = target_speed, approach_radius
    return (length - ra) / vd + (ra / vd) * math.log(vd / v_min) + (ra * v_min / vd - arrival_tolerance) / v_min


def hazard_clearance(straight: float, target_speed: float, curvature_rate: float, control_period: float) -> float:
    """The hazards' clearance from the planned route [m]: the reference's ``clearance_m`` plus the
    guidance's worst drift on the straight leg, rounded up to 0.1 m. The turn ends at the first
    control update (every ``control_period`` T [s]) at which the rover heads at or past the target,
    so its heading overshoots by up to ``Vd T kappa_cm`` (``curvature_rate``: the yaw rate per unit
    speed of the turn [rad/m], :meth:`Turn.yaw_rate` at 1 m/s); the straight leg then runs at 0 deg
    steer, so over its length ``straight`` [m] the path leaves the planned line by up to
    ``straight * sin(overshoot)`` before the approach steers back at the target."""
    overshoot = target_speed * control_period * curvature_rate
    drift = straight * math.sin(min(overshoot, 0.5 * math.pi))
    return math.ceil(10.0 * (float(reference_keys()["hazards"]["clearance_m"]) + drift) - 1e-9) / 10.0


def draw_route(seed: int, rover: Rover | None = None) -> RouteSpec:
    """The route of ``seed`` (an integer >= 0): the draws of the module doc, in that order, from
    ``numpy.random.default_rng(seed)``, and what follows from them for ``rover`` (default
    config/rover_exomars.yaml)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"route seed {seed!r}: must be an integer >= 0")
    seed = int(seed)
    rover = rover or load_rover()
    soils = load_soils()
    missing = [s for s in TABLE2_SOILS if s not in soils]
    if missing:
        raise ConfigError(f"config/soils.yaml lacks the Table 2 soils {', '.join(missing)}; known soils: {', '.join(sorted(soils))}")
    rng = np.random.default_rng(seed)
    distance = _uniform(rng, DISTANCE_M, "distance_m")
    bearing = _uniform(rng, (0.0, 360.0), "bearing_deg") % 360.0
    turn_angle = _uniform(rng, TURN_ANGLE_DEG, "turn_angle_deg")
    turn_steer = _uniform(rng, TURN_STEER_DEG, "turn_steer_deg")
    first_leg = _uniform(rng, FIRST_LEG_M, "first_leg_m")
    v_max_mh = rover.v_max / MH
    speed = _uniform(rng, (SPEED_FRACTION[0] * v_max_mh, SPEED_FRACTION[1] * v_max_mh), "target_speed_mh")
    soil = TABLE2_SOILS[int(rng.integers(len(TABLE2_SOILS)))]
    soil_error = _uniform(rng, SOIL_ERROR, "soil_error")
    hazard_seed = int(rng.integers(HAZARD_SEED_BOUND))

    psi0 = initial_heading(distance, math.radians(bearing), math.radians(turn_angle), turn_radius(rover, turn_steer), first_leg)
    heading = round(math.degrees(psi0) % 360.0, DECIMALS["heading_deg"]) % 360.0
    target = tuple(round(distance * f(math.radians(bearing)), DECIMALS["target_m"]) + 0.0 for f in (math.cos, math.sin))
    provisional = RouteSpec(seed, distance, bearing, turn_angle, turn_steer, first_leg, speed, soil, soil_error, hazard_seed,
                            heading, target, 0, (-1.0, 1.0, -1.0, 1.0), 0.0, 1.0)  # type: ignore[arg-type]
    cfg = route_config(provisional)
    route = planned_route(cfg, rover)
    lo, hi = np.vstack([route, [START]]).min(axis=0), np.vstack([route, [START]]).max(axis=0)
    area = (math.floor(lo[0] - HAZARD_MARGIN_M), math.ceil(hi[0] + HAZARD_MARGIN_M),
            math.floor(lo[1] - HAZARD_MARGIN_M), math.ceil(hi[1] + HAZARD_MARGIN_M))
    count = int(round(reference_hazard_density() * (area[1] - area[0]) * (area[3] - area[2])))
    straight = float(np.hypot(*(route[-1] - route[-2])))
    if straight <= cfg.approach_radius:  # not with the ranges above (test_routes checks their corners)
        raise ConfigError(f"route seed {seed}: the turn ends {straight:.1f} m from the target, within the approach radius "
                          f"{cfg.approach_radius:g} m; allowed are routes whose turn ends before the approach")
    clearance = hazard_clearance(straight, cfg.target_speed, cfg.turn(rover, cfg.turn_steer).yaw_rate(1.0), cfg.control_period)
    length = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
    duration = guidance_duration(length, cfg.target_speed, cfg.v_min, cfg.approach_radius, cfg.arrival_tolerance)
    return RouteSpec(seed, distance, bearing, turn_angle, turn_steer, first_leg, speed, soil, soil_error, hazard_seed,
                     heading, target, count, tuple(float(a) for a in area), clearance,  # type: ignore[arg-type]
                     float(math.ceil(DURATION_FACTOR * duration / 3600.0)))


def route_scenario(spec: RouteSpec) -> dict[str, Any]:
    """The route as the mapping of a ``kind: traverse`` scenario: every key of
    ``reference_traverse.yaml`` (in its order), the drawn and derived ones from ``spec``, the rest
    the reference's, plus ``route``: the generator, its seed and every draw."""
    ref = reference_keys()
    x, y = spec.target_m
    return {
        "kind": "traverse",
        "description": f"generated route {spec.seed}: {spec.soil} soil, target {spec.distance_m:.2f} m away at bearing "
                       f"{spec.bearing_deg:.2f} deg, {spec.turn_angle_deg:.2f} deg left turn at {spec.turn_steer_deg:.2f} deg steer",
        "soil": spec.soil,
        "slope_deg": ref["slope_deg"],
        "vehicle_model": ref["vehicle_model"],
        "steering": dict(ref["steering"]),
        "start": {"x_m": START[0], "y_m": START[1], "heading_deg": spec.heading_deg},
        "target": {"x_m": x, "y_m": y},
        "target_speed_mh": spec.target_speed_mh,
        "v_min_mh": ref["v_min_mh"],
        "first_leg_m": spec.first_leg_m,
        "turn_steer_deg": spec.turn_steer_deg,
        "approach_radius_m": ref["approach_radius_m"],
        "approach_steer_gain": ref["approach_steer_gain"],
        "arrival_tolerance_m": ref["arrival_tolerance_m"],
        "max_steer_deg": ref["max_steer_deg"],
        "control_period_s": ref["control_period_s"],
        "max_duration_h": spec.max_duration_h,
        "hazards": {
            "seed": spec.hazard_seed,
            "count": spec.hazard_count,
            "radius_m": list(ref["hazards"]["radius_m"]),
            "area_m": list(spec.hazard_area_m),
            "clearance_m": spec.hazard_clearance_m,
            "rover_half_width_m": ref["hazards"]["rover_half_width_m"],
        },
        "route": {
            "generator": GENERATOR,
            "seed": spec.seed,
            "distance_m": spec.distance_m,
            "bearing_deg": spec.bearing_deg,
            "turn_angle_deg": spec.turn_angle_deg,
            "turn_steer_deg": spec.turn_steer_deg,
            "first_leg_m": spec.first_leg_m,
            "target_speed_mh": spec.target_speed_mh,
            "soil": spec.soil,
            "soil_error": spec.soil_error,
            "hazard_seed": spec.hazard_seed,
        },
    }


def route_config(spec: RouteSpec) -> TraverseConfig:
    """The route as :class:`TraverseConfig` reads it from its file."""
    return TraverseConfig.from_mapping(route_scenario(spec), f"route_{spec.seed}")


def _v(value: Any) -> str:
    """A scalar in YAML: floats in their shortest exact form (always with a '.', which YAML 1.1 needs)."""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    text = repr(value)
    if "e" in text or "n" in text:  # 1e-05, inf, nan: not written by this module
        raise ConfigError(f"route value {value!r}: allowed are finite numbers written without an exponent")
    return text


def _flow(mapping: dict[str, Any]) -> str:
    return "{" + ", ".join(f"{k}: {_v(v)}" for k, v in mapping.items()) + "}"


def _list(values: Sequence[Any]) -> str:
    return "[" + ", ".join(_v(v) for v in values) + "]"


def route_yaml(spec: RouteSpec) -> str:
    """The route's scenario file: :func:`route_scenario` in the layout of
    ``config/scenarios/reference_traverse.yaml`` (same keys, order and inline comments), with a
    header naming the generator and its seed."""
    d = route_scenario(spec)
    s, h, r = d["steering"], d["hazards"], d["route"]
    rows: list[tuple[str, str]] = [
        (f"kind: {d['kind']}", "traverse: a guided drive to a target among hazards (rover_sim/world/traverse.py)"),
        (f"description: \"{d['description']}\"", ""),
        (f"soil: {d['soil']}", f"a soil name of config/soils.yaml, drawn from paper Table 2 ({', '.join(TABLE2_SOILS)})"),
        (f"slope_deg: {_v(d['slope_deg'])}", "inclination i of the plane [deg], in [0, 30]; rises towards +Y (the reference's)"),
        (f"vehicle_model: {d['vehicle_model']}", "the truth's vehicle model: paper | per_wheel; `localization_study --truth-model` overrides it"),
        ("steering:", "the reference's: the front and rear pairs steered by opposite angles (bicycle angles below)"),
        (f"  mode: {s['mode']}", "turn centre: front (on the rear-axle line) | front_rear (midway between front and rear)"),
        (f"  steered_axles: {s['steered_axles']}", "the mode's own axles | all: six-wheel Ackermann (per_wheel only)"),
        (f"  pair_angles: {s['pair_angles']}", "ackermann: inner and outer angles about the turn centre | equal: both at the bicycle angle"),
        (f"start: {_flow(d['start'])}", "initial pose [m, m, deg]: the heading whose planned turn ends heading at the target"),
        (f"target: {_flow(d['target'])}", "where the traverse ends [m]: route.distance_m at route.bearing_deg from the start"),
        (f"target_speed_mh: {_v(d['target_speed_mh'])}",
         f"Vd [m/h], drawn in [{SPEED_FRACTION[0]:g}, {SPEED_FRACTION[1]:g}] v_max (config/rover_exomars.yaml)"),
        (f"v_min_mh: {_v(d['v_min_mh'])}", "lower hold of the commanded speed [m/h], > 0: the wheels never lock"),
        (f"first_leg_m: {_v(d['first_leg_m'])}",
         f"first straight leg along the initial heading, tracked with Eq. 14 [m], drawn in [{FIRST_LEG_M[0]:g}, {FIRST_LEG_M[1]:g}]"),
        (f"turn_steer_deg: {_v(d['turn_steer_deg'])}",
         f"constant (bicycle) left steer of the turn [deg], drawn in [{TURN_STEER_DEG[0]:g}, {TURN_STEER_DEG[1]:g}]; the turn ends"),
        ("", "once the rover heads at the target, then it drives with 0 deg steer"),
        (f"approach_radius_m: {_v(d['approach_radius_m'])}", "within this distance of the target: proportional steering and speed [m] (> 0)"),
        (f"approach_steer_gain: {_v(d['approach_steer_gain'])}", "steer per heading error to the target in the approach [rad/rad] (> 0)"),
        (f"arrival_tolerance_m: {_v(d['arrival_tolerance_m'])}", "the traverse ends within this distance of the target [m] (> 0)"),
        (f"max_steer_deg: {_v(d['max_steer_deg'])}", "steering limit of every controller [deg], in (0, 45]"),
        (f"control_period_s: {_v(d['control_period_s'])}", "controls held over this period (zero-order hold) = the sensor period [s] (> 0)"),
        (f"max_duration_h: {_v(d['max_duration_h'])}",
         f"give up after this long [h] (> 0): {DURATION_FACTOR:g} x the guidance's duration on the planned route, whole hours"),
        ("hazards:", ""),
        (f"  seed: {h['seed']}", "numpy default_rng seed of the hazard field (drawn, route.hazard_seed; recorded in results)"),
        (f"  count: {h['count']}", "hazards drawn before those too close to the route are removed: the reference's density x area"),
        (f"  radius_m: {_list(h['radius_m'])}", "radius range [low, high] of a hazard (rock or crater) [m], drawn uniformly"),
        (f"  area_m: {_list(h['area_m'])}", f"x_min, x_max, y_min, y_max of the field [m]: the planned route's box + {HAZARD_MARGIN_M:g} m"),
        (f"  clearance_m: {_v(h['clearance_m'])}",
         "hazards closer than this (edge to route) to the planned route are removed [m] (>= 0): the"),
        ("", f"reference's {_v(float(reference_keys()['hazards']['clearance_m']))} m + the straight leg's worst drift from the turn's end "
             "(routes.hazard_clearance)"),
        (f"  rover_half_width_m: {_v(h['rover_half_width_m'])}", "half the rover's width [m] (>= 0): the truth path touches a hazard closer than this"),
        ("route:", f"what {GENERATOR} drew, in this order (TraverseConfig does not read it)"),
        (f"  generator: {r['generator']}", ""),
        (f"  seed: {r['seed']}", "numpy default_rng seed of every draw below"),
        (f"  distance_m: {_v(r['distance_m'])}", f"the target's distance from the start [m], in [{DISTANCE_M[0]:g}, {DISTANCE_M[1]:g}]"),
        (f"  bearing_deg: {_v(r['bearing_deg'])}", "the target's bearing from the start (from +X, CCW) [deg], in [0, 360)"),
        (f"  turn_angle_deg: {_v(r['turn_angle_deg'])}", f"heading change of the planned left turn [deg], in [{TURN_ANGLE_DEG[0]:g}, {TURN_ANGLE_DEG[1]:g}]"),
        (f"  turn_steer_deg: {_v(r['turn_steer_deg'])}", "= turn_steer_deg"),
        (f"  first_leg_m: {_v(r['first_leg_m'])}", "= first_leg_m"),
        (f"  target_speed_mh: {_v(r['target_speed_mh'])}", "= target_speed_mh"),
        (f"  soil: {r['soil']}", "= soil"),
        (f"  soil_error: {_v(r['soil_error'])}",
         f"relative soil mis-modelling for the study (--soil-error), in [{SOIL_ERROR[0]:g}, {SOIL_ERROR[1]:g}]; the truth's soil is exact"),
        (f"  hazard_seed: {r['hazard_seed']}", f"= hazards.seed, in [0, 2^{int(math.log2(HAZARD_SEED_BOUND))})"),
    ]
    header = [
        f"# A generated traverse route, generator seed {spec.seed}: `{PROG} --seed {spec.seed} --out FILE`.",
        "# The draws are recorded under `route`; the keys not drawn are the reference traverse's",
        "# (config/scenarios/reference_traverse.yaml). Run it with `localization_study --scenario FILE`.",
    ]
    body = [f"{code.ljust(COMMENT_COLUMN) if len(code) < COMMENT_COLUMN else code + '   '}# {comment}" if comment else code
            for code, comment in rows]
    return "\n".join(header + body) + "\n"


def write_route(spec: RouteSpec, path: str | Path) -> Path:
    """Write the route's scenario file (:func:`route_yaml`) to ``path``; returns the path."""
    path = Path(path)
    path.write_text(route_yaml(spec))
    return path


# -- the CLI ----------------------------------------------------------------------------------


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line naming what is wrong and what is allowed, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rover_sim.world.routes --seed S --out FILE``: draw the route of seed S and write
    it as a traverse scenario; bad arguments or an unwritable file: one line, exit 2."""
    parser = _OneLineParser(prog=PROG, description="Draw a random traverse route from a recorded seed and write it as a "
                                                   "traverse scenario YAML (kind: traverse) for `localization_study --scenario`.")
    parser.add_argument("--seed", type=int, required=True, help="the generator's seed, an integer >= 0 (recorded in the file)")
    parser.add_argument("--out", type=Path, required=True, help="the scenario file to write (its directory must exist)")
    args = parser.parse_args(argv)
    if args.seed < 0:
        parser.error(f"--seed {args.seed}: must be an integer >= 0")
    if not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: the directory {args.out.parent} does not exist")
    try:
        spec = draw_route(args.seed)
        write_route(spec, args.out)
    except (RoverSlipLocError, OSError) as exc:
        parser.error(f"--out {args.out}: {exc}".splitlines()[0])
    print(f"{args.out}: route {spec.seed}: {spec.soil}, target ({spec.target_m[0]:g}, {spec.target_m[1]:g}) m "
          f"({spec.distance_m:g} m at {spec.bearing_deg:g} deg), heading {spec.heading_deg:g} deg, {spec.turn_angle_deg:g} deg turn at "
          f"{spec.turn_steer_deg:g} deg, Vd {spec.target_speed_mh:g} m/h, soil error {spec.soil_error:g}, "
          f"{spec.hazard_count} hazards drawn (seed {spec.hazard_seed}) before clearing {spec.hazard_clearance_m:g} m around the route")
    return 0


if __name__ == "__main__":
    sys.exit(main())

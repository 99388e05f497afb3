"""The traversability study of paper §3 (METHOD §6, scenarios 1–3): runs and their numbers.

* :func:`run_drive` simulates a :class:`DriveScenario` with :func:`rover_sim.world.runner.simulate`
  (inputs held over each control period, velocities on the quasi-static balance of Eqs. 10–11,
  speed loop of Eqs. 12–13 at its fixed point) and, if asked, the kinematic bicycle model.
* :func:`drive_metrics` and :func:`loop_differences` reduce a run to the reported numbers.
* :func:`trafficability_limit` finds, per soil, the steepest slope whose steady straight-uphill
  slip (Eq. 5) stays below a threshold, by bisection with the quasi-static solver.
* :func:`replay_stiff` and :func:`replay_quasi_static` re-integrate a run with the same
  zero-order-hold wheel rates, as independent, tighter references (tests, benchmark).

SI units throughout; the metric names carry their unit when it is not SI.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.config import MH, Rover, load_rover, load_soil
from rover_slip_loc.physics.dynamics import integrate_stiff
from rover_slip_loc.physics.quasi_static import QuasiStaticSolver, solve_for_speed
from rover_slip_loc.physics.rover_model import RoverModel, gravity_in_body
from rover_slip_loc.physics.steering import Turn, bicycle_trajectory, turn
from rover_sim.world.controllers import Command
from rover_sim.world.runner import Controller, Trajectory, simulate
from rover_sim.world.scenarios import DriveScenario, TrafficabilityScenario

Progress = Callable[[float], None]
UPHILL = 0.5 * math.pi  # heading straight up the plane, which rises towards world +Y [rad]
BALANCE_TOL = 1e-6  # m/s^2: largest acceleration left for a quasi-static state to count as balanced


# --- drive runs ------------------------------------------------------------------------------


def scenario_turn(scenario: DriveScenario, rover: Rover) -> Turn:
    """The turn of the scenario's steering mode and bicycle angle, its steered axles and pair
    angles (METHOD §4; unsteered axles at 0)."""
    return turn(rover, scenario.steering_mode, scenario.steer, scenario.steered_axles, scenario.pair_angles)


def scenario_command(scenario: DriveScenario, rover: Rover) -> Command:
    """The constant command of a drive scenario: PD speed target Vd, or open-loop Omega = Vbar / R."""
    steer = scenario_turn(scenario, rover)
    if scenario.speed.mode == "pd":
        return Command(steer, target_speed=scenario.speed.target_speed)
    return Command(steer, wheel_rate=scenario.speed.commanded_speed / rover.wheel_radius)


def constant_controller(command: Command) -> Controller:
    """A controller that gives the same command at every control instant."""
    return lambda _t, _x, _y, _psi: command


def replay_controller(steer: Turn, wheel_rates: np.ndarray, control_period: float) -> Controller:
    """An open-loop controller replaying reference wheel rates Omega_k [rad/s], one per period."""
    rates = np.asarray(wheel_rates, dtype=float)

    def controller(t: float, _x: float, _y: float, _psi: float) -> Command:
        k = min(int(round(t / control_period)), len(rates) - 1)
        return Command(steer, wheel_rate=float(rates[k]))

    return controller


def kinematic_radius(scenario: DriveScenario, rover: Rover) -> float:
    """Turn radius of the kinematic bicycle model [m]: ``L / tan(delta)`` for front steering,
    ``(L/2) / tan(delta)`` for front and rear (METHOD §4); infinite when driving straight."""
    curvature = scenario_turn(scenario, rover).curvature
    return math.inf if curvature == 0.0 else 1.0 / abs(curvature)


def kinematic_speed(scenario: DriveScenario) -> float:
    """Speed the kinematic model drives at [m/s]: the commanded speed Vbar (open loop) or Vd (PD)."""
    speed = scenario.speed
    return speed.commanded_speed if speed.mode == "open_loop" else speed.target_speed  # type: ignore[return-value]


def bicycle_reference(scenario: DriveScenario, rover: Rover, t: np.ndarray) -> np.ndarray:
    """The kinematic bicycle model (METHOD §4) from the scenario's initial pose: ``dX/dt = V cos psi``,
    ``dY/dt = V sin psi``, ``dpsi/dt = V / R_turn``; array (len(t), 3) of X [m], Y [m], psi [rad].

    The turn centre of the bicycle is on the axle line through the Ackermann centre, so its
    radius is that of :func:`kinematic_radius` (38.66 m for front steering at 2 deg).
    """
    radius = kinematic_radius(scenario, rover)
    equivalent_wheelbase = rover.wheelbase if math.isinf(radius) else radius * math.tan(abs(scenario.steer))
    return bicycle_trajectory(t, scenario.x0, scenario.y0, scenario.psi0, kinematic_speed(scenario), scenario.steer, equivalent_wheelbase)


@dataclass
class DriveRun:
    """A simulated drive scenario: the time series, the kinematic reference if asked, wall time."""

    scenario: DriveScenario
    trajectory: Trajectory
    kinematic: np.ndarray | None  # (n, 3) X, Y, psi of the bicycle model at trajectory.t, or None
    wall_time: float  # [s]


def run_drive(scenario: DriveScenario, rover: Rover | None = None, *, progress: Progress | None = None, substeps: int = 1) -> DriveRun:
    """Simulate ``scenario`` (METHOD §6 scenarios 1–2): constant steering, PD speed loop at its
    fixed point or open-loop wheel rate, inputs held over each control period."""
    rover = rover or load_rover()
    model = RoverModel(rover, load_soil(scenario.soil), vehicle_model=scenario.vehicle_model)
    start = time.perf_counter()
    trajectory = simulate(
        model,
        scenario.slope,
        scenario.pose0,
        scenario.duration,
        constant_controller(scenario_command(scenario, rover)),
        control_period=scenario.control_period,
        substeps=substeps,
        v_min=scenario.speed.v_min,
        progress=progress,
    )
    wall = time.perf_counter() - start
    kinematic = bicycle_reference(scenario, rover, trajectory.t) if scenario.kinematic_reference else None
    return DriveRun(scenario, trajectory, kinematic, wall)


@dataclass(frozen=True)
class DriveMetrics:
    """The numbers reported per slope run (results.json ``slopes``)."""

    max_slip: float  # largest longitudinal slip of any wheel at any control instant [-]
    min_slip: float  # smallest (most negative: braking) slip [-]
    heading_change_deg: float  # total unwrapped heading change, end minus start [deg]
    max_commanded_speed_mh: float  # largest commanded speed Vbar = Omega R [m/h]
    mean_speed_mh: float  # time average of the ground speed hypot(u, v) [m/h]

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def drive_metrics(trajectory: Trajectory) -> DriveMetrics:
    """Slip extremes (Eq. 5, over all six wheels and all control instants), heading change,
    largest commanded speed and time-averaged speed (trapezoidal in time) of a run."""
    psi = np.unwrap(trajectory.psi)
    span = float(trajectory.t[-1] - trajectory.t[0])
    speed = trajectory.speed
    mean_speed = float(np.trapezoid(speed, trajectory.t) / span) if span > 0 else float(speed[0])
    return DriveMetrics(
        max_slip=float(np.max(trajectory.slip)),
        min_slip=float(np.min(trajectory.slip)),
        heading_change_deg=math.degrees(float(psi[-1] - psi[0])),
        max_commanded_speed_mh=float(np.max(trajectory.commanded_speed)) / MH,
        mean_speed_mh=mean_speed / MH,
    )


def loop_differences(run: DriveRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dynamic minus kinematic X [m], Y [m] and heading [rad] at every control instant
    (scenario 1, paper Fig. 4)."""
    if run.kinematic is None:
        raise ValueError(f"scenario {run.scenario.name} was run without the kinematic reference")
    traj = run.trajectory
    return traj.x - run.kinematic[:, 0], traj.y - run.kinematic[:, 1], np.unwrap(traj.psi) - run.kinematic[:, 2]


def ackermann_reference(scenario: DriveScenario, rover: Rover, t: np.ndarray) -> np.ndarray:
    """The no-slip motion of the centre of mass itself [m, m, rad], array (len(t), 3): rigid
    rotation about the Ackermann turn centre (body ``(x_c, 1/kappa)``, :class:`Turn`) at the
    kinematic yaw rate of a CoM moving at the commanded speed (``Turn.yaw_rate``).

    It differs from :func:`bicycle_reference` only by geometry: the bicycle follows the point on
    the axle line of the turn centre (radius ``1/kappa``), the CoM lies ``x_c`` off that line (for
    front steering 0.59 m ahead of the rear axle: radius ``hypot(1/kappa, x_c)``). Their
    difference is the part of the loop's dX, dY, dpsi that is not slip.
    """
    steer = scenario_turn(scenario, rover)
    t = np.asarray(t, dtype=float)
    speed = kinematic_speed(scenario)
    if steer.curvature == 0.0:
        return bicycle_reference(scenario, rover, t)
    rate = steer.yaw_rate(speed)
    c0, s0 = math.cos(scenario.psi0), math.sin(scenario.psi0)
    body_x, body_y = steer.centre_x, 1.0 / steer.curvature
    centre_x = scenario.x0 + c0 * body_x - s0 * body_y
    centre_y = scenario.y0 + s0 * body_x + c0 * body_y
    angle = rate * t
    rel_x, rel_y = scenario.x0 - centre_x, scenario.y0 - centre_y
    x = centre_x + np.cos(angle) * rel_x - np.sin(angle) * rel_y
    y = centre_y + np.sin(angle) * rel_x + np.cos(angle) * rel_y
    return np.column_stack([x, y, scenario.psi0 + angle])


# --- trafficability --------------------------------------------------------------------------


@dataclass(frozen=True)
class SteadyUphill:
    """The steady state of straight uphill driving under the speed loop on one slope."""

    slope: float  # [rad]
    balanced: bool  # a quasi-static balance with forward (uphill) motion exists
    slip: float  # steady longitudinal slip [-] (inf when not balanced)
    speed: float  # ground speed [m/s] (nan when not balanced)
    commanded_speed: float  # Vbar = Omega R [m/s]
    held_at_v_max: bool  # the speed loop is held at v_max (V < Vd there)


def steady_uphill(model: RoverModel, slope: float, target_speed: float, v_min: float) -> SteadyUphill:
    """Straight uphill (heading pi/2, no steering) on a slope [rad]: the speed loop's fixed
    point (``solve_for_speed``: V = Vd, Eqs. 12–13) within the v_min/v_max holds, and its slip
    (Eq. 5). If the loop would need Vbar > v_max, Vbar is held at v_max and the slip there counts.
    No balance with forward motion (the Newton solve fails, or u <= 0: the rover slides back)
    is reported as ``balanced=False``, slip = inf."""
    rover = model.rover
    radius = rover.wheel_radius
    straight = turn(rover, "front", 0.0)
    solver = QuasiStaticSolver(model)  # fresh: no warm start from another slope
    bounds = (v_min / radius, rover.v_max / radius)
    omega, state = solve_for_speed(
        solver, target_speed, model.rate_ratios(straight), straight.wheel_angles(rover),
        gravity_in_body(slope, UPHILL, rover.gravity), bounds,
    )
    commanded = omega * radius
    balanced = bool(state.converged and state.residual <= BALANCE_TOL and state.u > 0.0)
    return SteadyUphill(
        slope=slope,
        balanced=balanced,
        slip=float(np.max(state.wheels.slip)) if balanced else math.inf,
        speed=float(math.hypot(state.u, state.v)) if balanced else math.nan,
        commanded_speed=commanded,
        held_at_v_max=bool(omega >= bounds[1] * (1.0 - 1e-12)),
    )


@dataclass(frozen=True)
class TrafficabilityLimit:
    """Trafficability limit of one soil (METHOD §6 scenario 3)."""

    soil: str
    limit: float  # steepest slope found trafficable [rad] (within the bisection tolerance)
    threshold: float  # slip threshold [-]
    at_limit: SteadyUphill  # steady state at ``limit``
    beyond: SteadyUphill  # steady state at the upper end of the final bracket (untrafficable)
    bracket_note: str  # "" or why the limit sits at an end of the bracket
    sweep: tuple[SteadyUphill, ...]  # slip-versus-slope curve for the figure
    vehicle_model: str  # "paper" or "per_wheel"


def is_trafficable(state: SteadyUphill, threshold: float) -> bool:
    """A balance with uphill motion exists and its steady slip is below ``threshold``."""
    return state.balanced and state.slip < threshold


def trafficability_limit(soil_name: str, study: TrafficabilityScenario, rover: Rover | None = None) -> TrafficabilityLimit:
    """Bisection on the slope for the steepest one whose steady straight-uphill slip
    (:func:`steady_uphill`) stays below ``study.slip_threshold``. Assumes, as the physics gives,
    that the slip grows with the slope (checked on the sweep in the tests). Returns the lower
    end of the final bracket (a slope known to be trafficable)."""
    rover = rover or load_rover()
    model = RoverModel(rover, load_soil(soil_name), vehicle_model=study.vehicle_model)

    def state(slope: float) -> SteadyUphill:
        return steady_uphill(model, slope, study.target_speed, study.v_min)

    threshold = study.slip_threshold
    low, high = study.slope_low, study.slope_high
    at_low, at_high = state(low), state(high)
    note = ""
    if not is_trafficable(at_low, threshold):
        note = "untrafficable at the bracket's lower end"
        at_limit, beyond = at_low, at_low
    elif is_trafficable(at_high, threshold):
        note = "trafficable at the bracket's upper end: the limit is at least this"
        at_limit, beyond, low = at_high, at_high, high
    else:
        at_limit, beyond = at_low, at_high
        while high - low > study.tolerance:
            middle = 0.5 * (low + high)
            at_middle = state(middle)
            if is_trafficable(at_middle, threshold):
                low, at_limit = middle, at_middle
            else:
                high, beyond = middle, at_middle
    n_sweep = int(math.floor((study.slope_high - study.slope_low) / study.sweep_step + 1e-9)) + 1
    sweep = tuple(state(study.slope_low + k * study.sweep_step) for k in range(n_sweep))
    return TrafficabilityLimit(soil_name, low, threshold, at_limit, beyond, note, sweep, study.vehicle_model)


def run_trafficability(study: TrafficabilityScenario, rover: Rover | None = None, *, progress: Progress | None = None) -> list[TrafficabilityLimit]:
    """The limit of every soil of the study, in its order."""
    rover = rover or load_rover()
    limits = []
    for k, soil in enumerate(study.soils):
        limits.append(trafficability_limit(soil, study, rover))
        if progress is not None:
            progress((k + 1) / len(study.soils))
    return limits


# --- independent re-integrations of a run (references) ---------------------------------------


def replay_quasi_static(run: DriveRun, rover: Rover | None = None, *, substeps: int = 16) -> Trajectory:
    """The run again with the same zero-order-hold wheel rates (open loop, the recorded Omega of
    each period) and ``substeps`` Heun substeps per period instead of the run's own."""
    rover = rover or load_rover()
    scenario = run.scenario
    model = RoverModel(rover, load_soil(scenario.soil), vehicle_model=scenario.vehicle_model)
    rates = run.trajectory.commanded_speed[:-1] / rover.wheel_radius
    return simulate(
        model, scenario.slope, scenario.pose0, scenario.duration,
        replay_controller(scenario_turn(scenario, rover), rates, scenario.control_period),
        control_period=scenario.control_period, substeps=substeps, v_min=scenario.speed.v_min,
    )


def replay_stiff(run: DriveRun, rover: Rover | None = None, *, rtol: float = 1e-9, progress: Progress | None = None) -> np.ndarray:
    """The run again with the full stiff dynamics (Eqs. 10–11, ``integrate_stiff``, Radau) and the
    same zero-order-hold wheel rates: in each period Omega is held at the value the run used
    (PD law off), while u, v, r evolve as states (starting at u0 = the scenario's initial speed,
    v0 = r0 = 0) instead of sitting on the quasi-static balance. Returns (n, 7) states
    ``[X, Y, psi, u, v, r, Omega]`` at the run's control instants."""
    rover = rover or load_rover()
    scenario = run.scenario
    model = RoverModel(rover, load_soil(scenario.soil), vehicle_model=scenario.vehicle_model)
    steer = scenario_turn(scenario, rover)
    t = run.trajectory.t
    rates = run.trajectory.commanded_speed / rover.wheel_radius
    state = np.array([scenario.x0, scenario.y0, scenario.psi0, scenario.initial_speed, 0.0, 0.0, rates[0]])
    states = [state.copy()]
    for k in range(len(t) - 1):
        state[6] = rates[k]
        solution = integrate_stiff(model, scenario.slope, state, np.array([t[k], t[k + 1]]), steer, None, rtol=rtol)
        if not solution.success:
            raise RuntimeError(f"stiff replay failed in period {k}: {solution.message}")
        state = solution.y[:, -1].copy()
        states.append(state.copy())
        if progress is not None:
            progress((k + 1) / (len(t) - 1))
    return np.array(states)


def final_position_difference(x: float, y: float, x_ref: float, y_ref: float, distance: float) -> float:
    """|position - reference| as a percentage of the distance travelled [%]."""
    return 100.0 * math.hypot(x - x_ref, y - y_ref) / distance


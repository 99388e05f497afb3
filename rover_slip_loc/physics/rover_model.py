"""Six-wheel rover dynamics on a plane (paper Eqs. 5, 10, 11; METHOD §1, §2, §4).

Two vehicle models share this one code path and differ only where the wheels are driven
(:meth:`RoverModel.rate_ratios`) and where the longitudinal slip is taken (:func:`wheel_slips`):

* ``paper`` (the default, METHOD §1 Eq. 5 and Eq. 13): one commanded wheel rate ``Omega`` for
  all six wheels and one longitudinal slip for all of them, taken against the rover's speed
  ``V = hypot(u, v)`` at the centre of mass; a turn is made by the lateral forces alone.
* ``per_wheel``: each wheel's slip against its own centre's speed along its heading, each wheel
  driven at its own rate by an electronic differential (:meth:`Turn.wheel_rate_ratios`).

In both the sideslip is per wheel.

Wheels are ordered 1L, 1R, 2L, 2R, 3L, 3R (axle 1 = front, L = left, y > 0). The ground is a
plane inclined by ``i``, rising towards world +Y; the dynamics only need gravity resolved in the
body frame, ``g_body = (-g sin i sin psi, -g sin i cos psi, -g cos i)``, which is also minus the
specific force an accelerometer at rest reads. That is how the estimator feeds a measured slope.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import Rover, Soil, check_choice
from rover_slip_loc.physics.steering import ALL, STEERED_AXLES, Turn
from rover_slip_loc.physics.terramechanics import ContactModel, ContactOptions, ContactSolution

SPEED_EPS = 1e-6  # m/s: regularises slip and sideslip at standstill (1e-4 of the rover's speed)
PAPER, PER_WHEEL = "paper", "per_wheel"
VEHICLE_MODELS = (PAPER, PER_WHEEL)


def check_vehicle(vehicle_model: str, steered_axles: str | None = None) -> str:
    """``vehicle_model`` if it is known and, when given, ``steered_axles`` suits it; else a
    ConfigError naming the key and the allowed values. Six-wheel Ackermann (``all``) needs each
    wheel driven at its own rate, so it belongs to ``per_wheel`` (METHOD §4)."""
    check_choice("vehicle_model", vehicle_model, VEHICLE_MODELS)
    if steered_axles is not None:
        check_choice("steered_axles", steered_axles, STEERED_AXLES)
        if vehicle_model == PAPER and steered_axles == ALL:
            allowed = ", ".join(a for a in STEERED_AXLES if a != ALL)
            raise ConfigError(f"steered_axles = 'all' needs vehicle_model 'per_wheel' (six-wheel Ackermann with an "
                              f"electronic differential); with vehicle_model 'paper' the allowed values are {allowed}")
    return vehicle_model


def gravity_in_body(slope: float, psi: float, gravity: float, uphill_azimuth: float | None = None) -> np.ndarray:
    """Gravity acceleration in the body frame [m/s^2], shape (3,), on a plane inclined by
    ``slope`` rising towards +Y, for heading ``psi`` (from +X, counter-clockwise). Eq. 10's
    terms ``-g sin i sin psi`` and ``-g sin i cos psi`` are its x and y components.

    ``uphill_azimuth`` [rad, from +X, CCW]: the plane rises towards that azimuth instead (a
    local tangent plane of a terrain): ``-g (sin i cos(a - psi), sin i sin(a - psi), cos i)``,
    the body frame being the level frame yawed by ``psi`` and then tilted by ``i`` about the
    plane's level line (so ``a = pi/2`` is the formula above; ``None`` computes it as above)."""
    if uphill_azimuth is not None:
        off = uphill_azimuth - psi  # the uphill direction seen from the body's x axis, CCW
        return np.array([
            -gravity * math.sin(slope) * math.cos(off),
            -gravity * math.sin(slope) * math.sin(off),
            -gravity * math.cos(slope),
        ])
    return np.array([
        -gravity * math.sin(slope) * math.sin(psi),
        -gravity * math.sin(slope) * math.cos(psi),
        -gravity * math.cos(slope),
    ])


def slip_ratio(rim_speed: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
    """Longitudinal slip, Eq. 5: ``(R Omega - V) / (R Omega)`` when driving (R Omega >= V),
    ``(R Omega - V) / V`` when braking; i.e. ``(R Omega - V) / max(R Omega, V)``, which is C1 at
    ``R Omega = V``. Regularised at standstill (``SPEED_EPS``), clipped to [-1, 1]."""
    rim_speed = np.asarray(rim_speed, dtype=float)
    wheel_speed = np.asarray(wheel_speed, dtype=float)
    scale = np.maximum(np.abs(rim_speed), np.abs(wheel_speed))
    return np.clip((rim_speed - wheel_speed) / np.hypot(scale, SPEED_EPS), -1.0, 1.0)


def rover_speed(u: float, v: float) -> float:
    """The rover's speed V of Eq. 5 [m/s]: ``hypot(u, v)`` of the centre of mass, negative when
    it moves backwards (``u < 0``), so that wheels turning forwards on a rover sliding back
    have a driving slip (clipped at 1), as in the per-wheel model, not a small one."""
    return math.copysign(math.hypot(u, v), u)


def wheel_slips(vehicle_model: str, rim_speed: np.ndarray, u: float, v: float, v_long: np.ndarray) -> np.ndarray:
    """Longitudinal slip of the six wheels, shape (6,) (Eq. 5; the one place the two vehicle
    models differ in slip). ``paper``: one slip for all, :func:`slip_ratio` of the mean rim
    speed ``R Omega`` [m/s] (the commanded rate; measured rates are averaged) against the
    rover's speed :func:`rover_speed`. ``per_wheel``: each wheel's rim speed against its own
    centre's speed ``v_long`` along its heading."""
    rim_speed = np.broadcast_to(np.asarray(rim_speed, dtype=float), (6,))
    if vehicle_model == PAPER:
        return np.full(6, float(slip_ratio(np.mean(rim_speed), rover_speed(u, v))))
    return slip_ratio(rim_speed, v_long)


def sideslip_angle(v_long: np.ndarray, v_lat: np.ndarray) -> np.ndarray:
    """Sideslip ``alpha = atan2(V_lat, V_long)`` of the wheel centre in the wheel frame [rad],
    taken for forward rolling (``|V_long|``) and regularised at standstill; in (-pi/2, pi/2)."""
    return np.arctan2(v_lat, np.hypot(v_long, SPEED_EPS))


@dataclass(frozen=True)
class WheelState:
    """Per-wheel kinematics and contact, arrays of shape (6,)."""

    v_long: np.ndarray  # wheel-centre speed along the wheel heading [m/s]
    v_lat: np.ndarray  # ... to the wheel's left [m/s]
    slip: np.ndarray  # longitudinal slip s [-]
    sideslip: np.ndarray  # sideslip alpha [rad]
    contact: ContactSolution


class RoverModel:
    """The rover of Table 1 on one soil: wheel kinematics, contact forces and Eqs. 10–11, for
    the vehicle model ``paper`` (default) or ``per_wheel`` (see the module doc)."""

    def __init__(self, rover: Rover, soil: Soil, options: ContactOptions | None = None, vehicle_model: str = PAPER) -> None:
        self.rover = rover
        self.soil = soil
        self.vehicle_model = check_vehicle(vehicle_model)
        self.contact = ContactModel(soil, rover.wheel_radius, rover.wheel_width, rover.tyre_pressure, rover.gravity, options)
        self.wheel_x = rover.wheel_x
        self.wheel_y = rover.wheel_y

    def rate_ratios(self, turn: Turn) -> np.ndarray:
        """Each wheel's rate over the reference rate Omega, shape (6,) (the one place the two
        vehicle models differ in drive): ``paper``, all ones (one commanded rate, Eq. 13);
        ``per_wheel``, the electronic differential of :meth:`Turn.wheel_rate_ratios`."""
        if self.vehicle_model == PAPER:
            return np.ones(6)
        return turn.wheel_rate_ratios(self.rover)

    def wheel_loads(self, gravity_body: np.ndarray) -> np.ndarray:
        """W = m g cos(i) / n_w on every wheel [N], shape (6,) (METHOD §2: no load transfer)."""
        return np.full(6, self.rover.mass * max(-float(gravity_body[2]), 0.0) / 6.0)

    def wheel_state(self, u: float, v: float, r: float, omega: np.ndarray, delta: np.ndarray, loads: np.ndarray) -> WheelState:
        """Wheel kinematics and contact, shapes (6,): the centre velocity ``(u - r y, v + r x)``
        [m/s] rotated by the steering ``delta`` [rad] into the wheel frame, slip and sideslip
        (Eq. 5, :func:`wheel_slips`) for wheel rates ``omega`` [rad/s] (scalar or (6,)), and the contact solution
        (Eqs. 1–9) under ``loads`` [N]."""
        return self._wheel_state(u, v, r, omega, np.cos(delta), np.sin(delta), loads)

    def _wheel_state(self, u, v, r, omega, cos_d, sin_d, loads) -> WheelState:
        vx = u - r * self.wheel_y
        vy = v + r * self.wheel_x
        v_long = cos_d * vx + sin_d * vy
        v_lat = -sin_d * vx + cos_d * vy
        slip = wheel_slips(self.vehicle_model, self.rover.wheel_radius * np.asarray(omega, dtype=float), u, v, v_long)
        sideslip = sideslip_angle(v_long, v_lat)
        return WheelState(v_long, v_lat, slip, sideslip, self.contact.solve(loads, slip, sideslip))

    def accelerations(
        self, u: float, v: float, r: float, omega: np.ndarray, delta: np.ndarray, gravity_body: np.ndarray
    ) -> tuple[np.ndarray, WheelState]:
        """(du/dt, dv/dt, dr/dt) of Eqs. 10–11 [m/s^2, m/s^2, rad/s^2], shape (3,), and the wheel state.

        ``omega``: wheel angular rates [rad/s], shape (6,) (or scalar); ``delta``: steering
        angles [rad], shape (6,); ``gravity_body``: see :func:`gravity_in_body`.
        """
        cos_d, sin_d = np.cos(delta), np.sin(delta)
        wheels = self._wheel_state(u, v, r, omega, cos_d, sin_d, self.wheel_loads(gravity_body))
        fx, fy, mz = wheels.contact.fx, wheels.contact.fy, wheels.contact.mz
        m = self.rover.mass
        du = v * r + gravity_body[0] + (fx * cos_d - fy * sin_d).sum() / m
        dv = -u * r + gravity_body[1] + (fx * sin_d + fy * cos_d).sum() / m
        yaw_moment = fx * (-self.wheel_y * cos_d + self.wheel_x * sin_d) + fy * (self.wheel_y * sin_d + self.wheel_x * cos_d) + mz
        dr = yaw_moment.sum() / self.rover.yaw_inertia
        return np.array([du, dv, dr]), wheels


def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def world_velocity(u: float, v: float, psi: float) -> tuple[float, float]:
    """(dX/dt, dY/dt) = (u cos psi - v sin psi, u sin psi + v cos psi) (Eq. 11)."""
    c, s = math.cos(psi), math.sin(psi)
    return u * c - v * s, u * s + v * c

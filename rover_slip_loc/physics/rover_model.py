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
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import Rover, Soil, check_choice
from rover_slip_loc.physics.steering import ALL, STEERED_AXLES, Turn
from rover_slip_loc.physics.terramechanics import ContactModel, ContactOptions, ContactSolution, solve_contacts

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


def rover_speed(u, v):
    """The rover's speed V of Eq. 5 [m/s]: ``hypot(u, v)`` of the centre of mass, negative when
    it moves backwards (``u < 0``), so that wheels turning forwards on a rover sliding back
    have a driving slip (clipped at 1), as in the per-wheel model, not a small one. Scalars or
    arrays of one shape."""
    return np.copysign(np.hypot(u, v), u)


def wheel_slips(vehicle_model: str, rim_speed: np.ndarray, u, v, v_long: np.ndarray) -> np.ndarray:
    """Longitudinal slip of the six wheels, shape (..., 6) (Eq. 5; the one place the two vehicle
    models differ in slip). ``paper``: one slip for all, :func:`slip_ratio` of the mean rim
    speed ``R Omega`` [m/s] (the commanded rate; measured rates are averaged) against the
    rover's speed :func:`rover_speed`. ``per_wheel``: each wheel's rim speed against its own
    centre's speed ``v_long`` (..., 6) along its heading. ``u``, ``v``: scalars or arrays of
    ``v_long``'s leading shape; ``rim_speed``: scalar, (6,) or ``v_long``'s shape."""
    v_long = np.asarray(v_long, dtype=float)
    rim_speed = np.asarray(rim_speed, dtype=float)
    if rim_speed.shape != v_long.shape:
        rim_speed = np.broadcast_to(rim_speed, v_long.shape)
    if vehicle_model == PAPER:
        one = slip_ratio(rim_speed.mean(axis=-1), rover_speed(np.asarray(u, dtype=float), np.asarray(v, dtype=float)))
        return np.repeat(np.asarray(one)[..., None], v_long.shape[-1], axis=-1)
    return slip_ratio(rim_speed, v_long)


def sideslip_angle(v_long: np.ndarray, v_lat: np.ndarray) -> np.ndarray:
    """Sideslip ``alpha = atan2(V_lat, V_long)`` of the wheel centre in the wheel frame [rad],
    taken for forward rolling (``|V_long|``) and regularised at standstill; in (-pi/2, pi/2)."""
    return np.arctan2(v_lat, np.hypot(v_long, SPEED_EPS))


CONTACT_FIELDS = tuple(f.name for f in fields(ContactSolution))


@dataclass(frozen=True)
class WheelState:
    """Per-wheel kinematics and contact, arrays of shape (6,) (or (P, 6) for P points of
    :func:`batch_accelerations`; :meth:`point` is one of them)."""

    v_long: np.ndarray  # wheel-centre speed along the wheel heading [m/s]
    v_lat: np.ndarray  # ... to the wheel's left [m/s]
    slip: np.ndarray  # longitudinal slip s [-]
    sideslip: np.ndarray  # sideslip alpha [rad]
    contact: ContactSolution

    def point(self, k: int) -> WheelState:
        """The wheels of point ``k`` of a batch: every field (6,)."""
        contact = ContactSolution(*(getattr(self.contact, name)[k] for name in CONTACT_FIELDS))
        return WheelState(self.v_long[k], self.v_lat[k], self.slip[k], self.sideslip[k], contact)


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
        """W = m g cos(i) / n_w on every wheel [N], shape (6,) (METHOD §2: no load transfer);
        for gravities (P, 3), shape (P, 6)."""
        g_z = np.asarray(gravity_body, dtype=float)[..., 2]
        return np.repeat(self.rover.mass * np.maximum(-g_z, 0.0)[..., None] / 6.0, 6, axis=-1)

    def wheel_state(self, u: float, v: float, r: float, omega: np.ndarray, delta: np.ndarray, loads: np.ndarray) -> WheelState:
        """Wheel kinematics and contact, shapes (6,): the centre velocity ``(u - r y, v + r x)``
        [m/s] rotated by the steering ``delta`` [rad] into the wheel frame, slip and sideslip
        (Eq. 5, :func:`wheel_slips`) for wheel rates ``omega`` [rad/s] (scalar or (6,)), and the contact solution
        (Eqs. 1–9) under ``loads`` [N]."""
        one = [np.array([x], dtype=float) for x in (u, v, r)]
        delta = np.asarray(delta, dtype=float)[None, :]
        return _wheel_states((self,), ONE_POINT, *one, _one_point(omega), np.cos(delta), np.sin(delta), _one_point(loads)).point(0)

    def accelerations(
        self, u: float, v: float, r: float, omega: np.ndarray, delta: np.ndarray, gravity_body: np.ndarray
    ) -> tuple[np.ndarray, WheelState]:
        """(du/dt, dv/dt, dr/dt) of Eqs. 10–11 [m/s^2, m/s^2, rad/s^2], shape (3,), and the wheel state.

        ``omega``: wheel angular rates [rad/s], shape (6,) (or scalar); ``delta``: steering
        angles [rad], shape (6,); ``gravity_body``: see :func:`gravity_in_body`. The batch of one
        point of :func:`batch_accelerations`.
        """
        one = [np.array([x], dtype=float) for x in (u, v, r)]
        acc, wheels = batch_accelerations((self,), ONE_POINT, *one, _one_point(omega),
                                          np.asarray(delta, dtype=float)[None, :], np.asarray(gravity_body, dtype=float)[None, :])
        return acc[0], wheels.point(0)


ONE_POINT = np.zeros(1, dtype=np.intp)  # ``which`` of a batch of one point (never modified)
ONE_POINT.flags.writeable = False


def _one_point(values) -> np.ndarray:
    """A wheel quantity given as a scalar or (6,) as the (1, 6) of a batch of one point."""
    values = np.asarray(values, dtype=float)
    return values.reshape(1, 6) if values.size == 6 else np.full((1, 6), float(values))


def batch_accelerations(models: Sequence[RoverModel], which: np.ndarray, u: np.ndarray, v: np.ndarray, r: np.ndarray,
                        omega: np.ndarray, delta: np.ndarray, gravity_body: np.ndarray) -> tuple[np.ndarray, WheelState]:
    """:meth:`RoverModel.accelerations` at P points at once, point ``k`` on ``models[which[k]]``
    (the models of one rover and vehicle model, each on its own soil): ``u, v, r`` (P,) [m/s,
    m/s, rad/s], ``omega`` (P, 6) [rad/s], ``delta`` (P, 6) [rad], ``gravity_body`` (P, 3)
    [m/s^2]; returns the accelerations (P, 3) and the wheel state, fields (P, 6). Every wheel of
    every point is one call of the contact kernel."""
    first = models[0]
    if any(m.rover is not first.rover or m.vehicle_model != first.vehicle_model for m in models[1:]):
        raise ConfigError("batch_accelerations: the models must share one rover and one vehicle model")
    cos_d, sin_d = np.cos(delta), np.sin(delta)
    loads = first.wheel_loads(gravity_body)
    wheels = _wheel_states(models, which, u, v, r, omega, cos_d, sin_d, loads)
    fx, fy, mz = wheels.contact.fx, wheels.contact.fy, wheels.contact.mz
    rover = first.rover
    x, y = first.wheel_x, first.wheel_y
    acc = np.empty((len(u), 3))
    acc[:, 0] = v * r + gravity_body[:, 0] + (fx * cos_d - fy * sin_d).sum(axis=-1) / rover.mass
    acc[:, 1] = -u * r + gravity_body[:, 1] + (fx * sin_d + fy * cos_d).sum(axis=-1) / rover.mass
    yaw_moment = fx * (-y * cos_d + x * sin_d) + fy * (y * sin_d + x * cos_d) + mz
    acc[:, 2] = yaw_moment.sum(axis=-1) / rover.yaw_inertia
    return acc, wheels


def _wheel_states(models, which, u, v, r, omega, cos_d, sin_d, loads) -> WheelState:
    """The wheel states (fields (P, 6)) of P points (``u, v, r`` (P,), the rest (P, 6)), point
    ``k`` on ``models[which[k]]``: kinematics, slip (Eq. 5) and one kernel call for the contacts."""
    first = models[0]
    vx = u[:, None] - r[:, None] * first.wheel_y
    vy = v[:, None] + r[:, None] * first.wheel_x
    v_long = cos_d * vx + sin_d * vy
    v_lat = -sin_d * vx + cos_d * vy
    slip = wheel_slips(first.vehicle_model, first.rover.wheel_radius * omega, u, v, v_long)
    sideslip = sideslip_angle(v_long, v_lat)
    shape = v_long.shape
    flat = [np.ascontiguousarray(a, dtype=float).ravel() for a in (loads, slip, sideslip)]
    contact = solve_contacts([m.contact for m in models], np.repeat(np.asarray(which, dtype=np.intp), shape[1]), *flat)
    contact = ContactSolution(*(getattr(contact, name).reshape(shape) for name in CONTACT_FIELDS))
    return WheelState(v_long, v_lat, slip, sideslip, contact)


def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def world_velocity(u: float, v: float, psi: float) -> tuple[float, float]:
    """(dX/dt, dY/dt) = (u cos psi - v sin psi, u sin psi + v cos psi) (Eq. 11)."""
    c, s = math.cos(psi), math.sin(psi)
    return u * c - v * s, u * s + v * c

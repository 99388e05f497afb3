"""Six-wheel rover dynamics on a plane (paper Eqs. 5, 10, 11; METHOD §2, §4).

Wheels are ordered 1L, 1R, 2L, 2R, 3L, 3R (axle 1 = front, L = left, y > 0). The ground is a
plane inclined by ``i``, rising towards world +Y; the dynamics only need gravity resolved in the
body frame, ``g_body = (-g sin i sin psi, -g sin i cos psi, -g cos i)``, which is also minus the
specific force an accelerometer at rest reads. That is how the estimator feeds a measured slope.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.config import Rover, Soil
from rover_slip_loc.physics.terramechanics import ContactModel, ContactOptions, ContactSolution

SPEED_EPS = 1e-6  # m/s: regularises slip and sideslip at standstill (1e-4 of the rover's speed)


def gravity_in_body(slope: float, psi: float, gravity: float) -> np.ndarray:
    """Gravity acceleration in the body frame [m/s^2], shape (3,), on a plane inclined by
    ``slope`` rising towards +Y, for heading ``psi`` (from +X, counter-clockwise). Eq. 10's
    terms ``-g sin i sin psi`` and ``-g sin i cos psi`` are its x and y components."""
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
    """The rover of Table 1 on one soil: wheel kinematics, contact forces and Eqs. 10–11."""

    def __init__(self, rover: Rover, soil: Soil, options: ContactOptions | None = None) -> None:
        self.rover = rover
        self.soil = soil
        self.contact = ContactModel(soil, rover.wheel_radius, rover.wheel_width, rover.tyre_pressure, rover.gravity, options)
        self.wheel_x = rover.wheel_x
        self.wheel_y = rover.wheel_y

    def wheel_loads(self, gravity_body: np.ndarray) -> np.ndarray:
        """W = m g cos(i) / n_w on every wheel [N], shape (6,) (METHOD §2: no load transfer)."""
        return np.full(6, self.rover.mass * max(-float(gravity_body[2]), 0.0) / 6.0)

    def wheel_state(self, u: float, v: float, r: float, omega: np.ndarray, delta: np.ndarray, loads: np.ndarray) -> WheelState:
        """Wheel kinematics and contact, shapes (6,): the centre velocity ``(u - r y, v + r x)``
        [m/s] rotated by the steering ``delta`` [rad] into the wheel frame, slip and sideslip
        (Eq. 5) for wheel rates ``omega`` [rad/s] (scalar or (6,)), and the contact solution
        (Eqs. 1–9) under ``loads`` [N]."""
        return self._wheel_state(u, v, r, omega, np.cos(delta), np.sin(delta), loads)

    def _wheel_state(self, u, v, r, omega, cos_d, sin_d, loads) -> WheelState:
        vx = u - r * self.wheel_y
        vy = v + r * self.wheel_x
        v_long = cos_d * vx + sin_d * vy
        v_lat = -sin_d * vx + cos_d * vy
        slip = slip_ratio(self.rover.wheel_radius * np.asarray(omega, dtype=float), v_long)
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

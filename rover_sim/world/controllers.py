"""Controllers of METHOD §5: the PD speed loop (Eqs. 12–13) and path following (Eq. 14)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.rover_model import wrap_angle
from rover_slip_loc.physics.steering import Turn


HOLD_TOLERANCE = 1e-9  # relative: how close to a bound the v_min / v_max holds engage


@dataclass(frozen=True)
class SpeedGains:
    """Eq. 12 gains: dOmega/dt = -Kp (V - Vd) - Kd1 du/dt - Kd2 dv/dt."""

    kp: float = 200.0  # [rad/s^2 per m/s]
    kd1: float = 50.0  # [rad/s^2 per m/s^2]
    kd2: float = 50.0  # [rad/s^2 per m/s^2]


@dataclass(frozen=True)
class PDSpeedLaw:
    """Eqs. 12–13 as a wheel-rate law for :func:`rover_slip_loc.physics.dynamics.integrate_stiff`.

    ``dOmega/dt = -Kp (V - Vd) - Kd1 du/dt - Kd2 dv/dt`` with ``V = hypot(u, v)``, held at 0 when
    the commanded speed ``Vbar = Omega R`` is at or above ``v_max`` and would grow, or at or
    below ``v_min`` and would shrink (so the wheels never lock).
    """

    target_speed: float  # Vd [m/s]
    v_min: float  # [m/s], > 0
    v_max: float  # [m/s]
    wheel_radius: float  # R [m]
    gains: SpeedGains = SpeedGains()

    def __call__(self, t: float, state: np.ndarray, du: float, dv: float) -> float:
        u, v, omega = state[3], state[4], state[6]
        g = self.gains
        rate = -g.kp * (math.hypot(u, v) - self.target_speed) - g.kd1 * du - g.kd2 * dv
        commanded = omega * self.wheel_radius
        # A relative tolerance: Omega = v_max / R must engage the hold despite rounding.
        if (commanded >= self.v_max * (1.0 - HOLD_TOLERANCE) and rate > 0.0) or (commanded <= self.v_min * (1.0 + HOLD_TOLERANCE) and rate < 0.0):
            return 0.0
        return rate


@dataclass(frozen=True)
class PathGains:
    """Eq. 14 gains: delta = -Kd d + Kh (psi* - psi)."""

    kd: float = 0.08  # [rad/m]
    kh: float = 0.02  # [rad/rad]


def line_steer(x: float, y: float, psi: float, start: tuple[float, float], heading: float, gains: PathGains, max_steer: float) -> float:
    """Eq. 14 for the line through ``start`` with heading ``psi*``: ``d`` is the signed distance
    of (x, y) from the line, positive to its left, so a positive ``d`` steers right."""
    dx, dy = x - start[0], y - start[1]
    distance = -math.sin(heading) * dx + math.cos(heading) * dy
    delta = -gains.kd * distance + gains.kh * wrap_angle(heading - psi)
    return float(np.clip(delta, -max_steer, max_steer))


@dataclass(frozen=True)
class Command:
    """What the rover is told for the next control period.

    Either ``target_speed`` (closed loop: the quasi-static fixed point of the PD loop, within
    the v_min/v_max holds) or ``wheel_rate`` (open loop: the reference wheel rate Omega), and
    the :class:`Turn` that sets every wheel's steering angle and rate ratio.
    """

    turn: Turn
    target_speed: float | None = None  # Vd [m/s]
    wheel_rate: float | None = None  # Omega [rad/s]

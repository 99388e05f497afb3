"""All-wheel Ackermann steering and the kinematic bicycle reference model (METHOD §4).

Body frame x forward, y left; steering angles positive to the left. A turn is described by its
curvature ``kappa = 1/R_turn`` (positive: a left turn, centre at ``y = +R_turn``) and the x of
the turn centre in the body frame. Every wheel steers about that one centre.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics.config import Rover
from rover_slip_loc.errors import ConfigError


@dataclass(frozen=True)
class Turn:
    """A turn about one instantaneous centre: curvature ``kappa = 1/R_turn`` [1/m] (positive: a
    left turn, centre at ``y = +R_turn``) and the centre's x in the body frame [m]."""

    curvature: float
    centre_x: float

    def wheel_angles(self, rover: Rover) -> np.ndarray:
        """Steering angles delta_ij [rad], shape (6,), wheels 1L, 1R, 2L, 2R, 3L, 3R.

        The wheel at (x, y) rolls perpendicular to the line joining it to the turn centre
        (Ackermann condition): ``tan delta = kappa (x - x_c) / (1 - kappa y)``, finite as
        ``kappa -> 0`` (straight driving: all zeros).
        """
        return np.arctan2(self.curvature * (rover.wheel_x - self.centre_x), 1.0 - self.curvature * rover.wheel_y)

    def wheel_rate_ratios(self, rover: Rover) -> np.ndarray:
        """Each wheel's rim speed over the centre of mass's speed when nothing slips: the ratio
        of their distances to the turn centre, shape (6,). Commanding ``Omega_ij = ratio_ij V / R``
        (an electronic differential) makes the rover follow the kinematic turn on hard ground."""
        kappa, xc = self.curvature, self.centre_x
        wheel = np.hypot(kappa * (rover.wheel_x - xc), 1.0 - kappa * rover.wheel_y)
        return wheel / math.hypot(kappa * xc, 1.0)

    def yaw_rate(self, speed: float) -> float:
        """Kinematic yaw rate [rad/s] of the centre of mass moving at ``speed`` [m/s]."""
        return speed * self.curvature / math.hypot(self.curvature * self.centre_x, 1.0)


def front_turn(rover: Rover, delta_front: float) -> Turn:
    """Front-axle steering by a bicycle angle ``delta_front`` [rad]: the turn centre lies on the
    rear-axle line, ``R_turn = L / tan(delta_front)`` (38.66 m for 2 deg)."""
    return Turn(math.tan(delta_front) / rover.wheelbase, rover.axle_x[2])


def front_rear_turn(rover: Rover, delta: float) -> Turn:
    """Front and rear axles steered by equal and opposite bicycle angles ``±delta`` [rad]: the
    turn centre lies midway between the front and rear axles, ``R_turn = (L/2) / tan(delta)``."""
    front_x, rear_x = rover.axle_x[0], rover.axle_x[2]
    return Turn(math.tan(delta) / (0.5 * rover.wheelbase), 0.5 * (front_x + rear_x))


STEERING_MODES = {"front": front_turn, "front_rear": front_rear_turn}


def turn(rover: Rover, mode: str, delta: float) -> Turn:
    """The turn of a steering ``mode`` (``front`` or ``front_rear``) at bicycle angle ``delta``."""
    if mode not in STEERING_MODES:
        raise ConfigError(f"steering mode {mode!r}: allowed values are {', '.join(STEERING_MODES)}")
    return STEERING_MODES[mode](rover, delta)


def bicycle_rates(psi: float, speed: float, delta: float, wheelbase: float) -> tuple[float, float, float]:
    """Kinematic bicycle model: (dX/dt, dY/dt, dpsi/dt) = (V cos psi, V sin psi, V tan(delta)/L)."""
    return speed * math.cos(psi), speed * math.sin(psi), speed * math.tan(delta) / wheelbase


def bicycle_trajectory(t: np.ndarray, x0: float, y0: float, psi0: float, speed: float, delta: float, wheelbase: float) -> np.ndarray:
    """Closed-form bicycle trajectory at constant speed and steer: array (len(t), 3) of X, Y, psi."""
    t = np.asarray(t, dtype=float)
    rate = speed * math.tan(delta) / wheelbase
    psi = psi0 + rate * t
    if abs(rate) < 1e-15:
        return np.column_stack([x0 + speed * t * math.cos(psi0), y0 + speed * t * math.sin(psi0), psi])
    radius = speed / rate
    x = x0 + radius * (np.sin(psi) - math.sin(psi0))
    y = y0 - radius * (np.cos(psi) - math.cos(psi0))
    return np.column_stack([x, y, psi])

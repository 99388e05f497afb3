"""Steering of the steered axles about one turn centre, and the kinematic bicycle model (METHOD §4).

Body frame x forward, y left; steering angles positive to the left. A turn is described by its
curvature ``kappa = 1/R_turn`` (positive: a left turn, centre at ``y = +R_turn``), the x of the
turn centre in the body frame, and which axles steer towards it:

* ``front``: the front pair only (the paper's loop, §6.1); the centre lies on the rear-axle line;
* ``front_rear``: the front and rear pairs by opposite angles (the paper's slopes, §6.2); the
  centre lies midway between them;
* ``all``: six-wheel Ackermann, the middle pair too (the ``per_wheel`` vehicle model only).

Wheels of an axle that does not steer stay at 0. A steered pair takes its inner and outer
angles from the Ackermann condition about the turn centre (``pair_angles="ackermann"``), or
both the angle of the bicycle model's wheel on that axle (``"equal"``). With three axles and
fewer than three steered the rover is over-constrained: the middle wheels cannot roll without
sideslip, and the real turn follows from the lateral force balance, not from this geometry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.physics.config import Rover, check_choice

FRONT, FRONT_REAR, ALL = "front", "front_rear", "all"
STEERED_AXLES = (FRONT, FRONT_REAR, ALL)
PAIR_ANGLES = ("ackermann", "equal")
# The axles (0 = front, 1 = middle, 2 = rear) whose wheels steer.
_AXLES = {FRONT: (0,), FRONT_REAR: (0, 2), ALL: (0, 1, 2)}
# Which of the wheels 1L, 1R, 2L, 2R, 3L, 3R steer, per steered_axles: built once (wheel_angles is on
# the stiff integrator's right-hand side), read-only.
_STEERED = {name: np.repeat(np.isin(np.arange(3), axles), 2) for name, axles in _AXLES.items()}
for _mask in _STEERED.values():
    _mask.flags.writeable = False


@dataclass(frozen=True)
class Turn:
    """A turn about one instantaneous centre: curvature ``kappa = 1/R_turn`` [1/m] (positive: a
    left turn, centre at ``y = +R_turn``), the centre's x in the body frame [m], the axles that
    steer (``front``, ``front_rear`` or ``all``) and how a steered pair shares its angle."""

    curvature: float
    centre_x: float
    steered_axles: str = ALL
    pair_angles: str = "ackermann"

    def __post_init__(self) -> None:
        check_choice("steered_axles", self.steered_axles, STEERED_AXLES)
        check_choice("pair_angles", self.pair_angles, PAIR_ANGLES)

    def steered(self) -> np.ndarray:
        """Which of the wheels 1L, 1R, 2L, 2R, 3L, 3R steer, boolean (6,)."""
        return _STEERED[self.steered_axles]

    def wheel_angles(self, rover: Rover) -> np.ndarray:
        """Steering angles delta_ij [rad], shape (6,), wheels 1L, 1R, 2L, 2R, 3L, 3R.

        A steered wheel at (x, y) rolls perpendicular to the line joining it to the turn centre
        (Ackermann condition): ``tan delta = kappa (x - x_c) / (1 - kappa y)``, finite as
        ``kappa -> 0`` (straight driving: all zeros); with ``pair_angles="equal"`` both wheels
        of the pair take the angle at ``y = 0`` (the bicycle model's wheel). Unsteered: 0.
        """
        y = 0.0 if self.pair_angles == "equal" else rover.wheel_y
        angles = np.arctan2(self.curvature * (rover.wheel_x - self.centre_x), 1.0 - self.curvature * y)
        return np.where(self.steered(), angles, 0.0)

    def wheel_rate_ratios(self, rover: Rover) -> np.ndarray:
        """Each wheel's rim speed over the centre of mass's speed when nothing slips: the ratio
        of their distances to the turn centre, shape (6,). Commanding ``Omega_ij = ratio_ij V / R``
        (an electronic differential, the ``per_wheel`` vehicle model) makes a six-wheel-steered
        rover follow the kinematic turn on hard ground."""
        kappa, xc = self.curvature, self.centre_x
        wheel = np.hypot(kappa * (rover.wheel_x - xc), 1.0 - kappa * rover.wheel_y)
        return wheel / math.hypot(kappa * xc, 1.0)

    def yaw_rate(self, speed: float) -> float:
        """Kinematic yaw rate [rad/s] of the centre of mass moving at ``speed`` [m/s]."""
        return speed * self.curvature / math.hypot(self.curvature * self.centre_x, 1.0)


def front_turn(rover: Rover, delta_front: float, steered_axles: str = FRONT, pair_angles: str = "ackermann") -> Turn:
    """Front-axle steering by a bicycle angle ``delta_front`` [rad]: the turn centre lies on the
    rear-axle line, ``R_turn = L / tan(delta_front)`` (38.66 m for 2 deg). ``steered_axles``:
    ``front`` (the paper) or ``all`` (the middle pair steers about the same centre too)."""
    _check_axles(FRONT, steered_axles)
    return Turn(math.tan(delta_front) / rover.wheelbase, rover.axle_x[2], steered_axles, pair_angles)


def front_rear_turn(rover: Rover, delta: float, steered_axles: str = FRONT_REAR, pair_angles: str = "ackermann") -> Turn:
    """Front and rear axles steered by equal and opposite bicycle angles ``±delta`` [rad]: the
    turn centre lies midway between the front and rear axles, ``R_turn = (L/2) / tan(delta)``.
    ``steered_axles``: ``front_rear`` (the paper) or ``all``."""
    _check_axles(FRONT_REAR, steered_axles)
    front_x, rear_x = rover.axle_x[0], rover.axle_x[2]
    return Turn(math.tan(delta) / (0.5 * rover.wheelbase), 0.5 * (front_x + rear_x), steered_axles, pair_angles)


STEERING_MODES = {FRONT: front_turn, FRONT_REAR: front_rear_turn}


def _check_axles(mode: str, steered_axles: str) -> None:
    check_choice("steered_axles", steered_axles, STEERED_AXLES)
    if steered_axles not in (mode, ALL):
        raise ConfigError(f"steered_axles = {steered_axles!r} contradicts steering mode {mode!r} (the turn centre of "
                          f"steering the {mode.replace('_', ' and ')} axles): allowed values are {mode}, {ALL}")


def turn(rover: Rover, mode: str, delta: float, steered_axles: str | None = None, pair_angles: str = "ackermann") -> Turn:
    """The turn of a steering ``mode`` (``front`` or ``front_rear``: where the turn centre lies) at
    bicycle angle ``delta``; ``steered_axles`` defaults to the mode's own axles (middle at 0)."""
    check_choice("steering mode", mode, tuple(STEERING_MODES))
    return STEERING_MODES[mode](rover, delta, mode if steered_axles is None else steered_axles, pair_angles)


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

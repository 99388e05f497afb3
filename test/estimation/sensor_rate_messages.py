"""Sensor-rate ``joint_states`` and ``imu/data`` messages of a known drive, for the stream and node
tests: wheel rates, steering, yaw rate and specific force constant within each period (a new
value per period, seeded), wheel angles their exact integral, each topic at its own rate with
its own phase and jittered stamps (+-30 % of the interval, none within 0.1 ms of a boundary)."""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, time_from_seconds

GRAVITY = 3.711  # m/s^2, Mars


@dataclass(frozen=True)
class Drive:
    """Per period k (``((k-1) T, k T]``, k = 1..n): ``rates`` (n, 6) [rad/s], ``steer`` (n, 6)
    [rad], ``yaw`` (n,) [rad/s], ``force`` (n, 3) [m/s^2]."""

    period_s: float
    rates: np.ndarray
    steer: np.ndarray
    yaw: np.ndarray
    force: np.ndarray

    @classmethod
    def random(cls, periods: int, period_s: float, seed: int) -> Drive:
        rng = np.random.default_rng(seed)
        return cls(period_s, 0.078 * (1.0 + 0.05 * rng.standard_normal((periods, 6))), 0.02 * rng.standard_normal((periods, 6)),
                   2e-4 * rng.standard_normal(periods), np.array([0.1, 0.05, GRAVITY]) + 0.01 * rng.standard_normal((periods, 3)))

    def index(self, t: np.ndarray) -> np.ndarray:
        """The period index (0-based) holding each stamp."""
        return np.clip(np.ceil(t / self.period_s).astype(int) - 1, 0, len(self.yaw) - 1)

    def angles(self, t: np.ndarray) -> np.ndarray:
        """(n, 6) the drive angles at ``t``: the exact integral of the rates from 0."""
        k = self.index(t)
        before = np.concatenate([np.zeros((1, 6)), np.cumsum(self.rates * self.period_s, axis=0)])
        return before[k] + self.rates[k] * (t - k * self.period_s)[:, None]


def stamps(rate_hz: float, end_s: float, rng: np.random.Generator, period_s: float) -> np.ndarray:
    dt = 1.0 / rate_hz
    t = np.arange(rng.uniform(0.1, 0.9) * dt, end_s, dt)
    t = t + rng.uniform(-0.3, 0.3, t.size) * dt
    t = np.round(t, 9)
    return t[(t > 0.0) & (np.abs(t / period_s - np.round(t / period_s)) * period_s > 1e-4) & (t <= end_s)]


def messages(drive: Drive, *, js_hz: float = 50.0, imu_hz: float = 200.0, seed: int = 5, frame: str = "base_link",
             end_s: float | None = None, on_boundaries: bool = False) -> list[tuple[str, object]]:
    """``("js" | "imu", message)`` of both topics in stamp order. ``on_boundaries``: each topic
    also samples every period's end, so that no sample straddles a change of the drive (a change
    between two samples is not representable: the later sample holds its value back over both)."""
    rng = np.random.default_rng(seed)
    end = len(drive.yaw) * drive.period_s if end_s is None else end_s
    out = []
    ends = drive.period_s * np.arange(1, len(drive.yaw) + 1) if on_boundaries else np.zeros(0)
    ends = ends[ends <= end]
    tw = np.union1d(stamps(js_hz, end, rng, drive.period_s), ends)
    for t, k, a in zip(tw, drive.index(tw), drive.angles(tw)):
        m = SimpleNamespace(wheel_rates=drive.rates[k], steer=drive.steer[k], wheel_torques=None)
        out.append((float(t), "js", joint_state_from_measurement(m, a, time_from_seconds(float(t)))))
    ti = np.union1d(stamps(imu_hz, end, rng, drive.period_s), ends)
    for t, k in zip(ti, drive.index(ti)):
        m = SimpleNamespace(yaw_rate=drive.yaw[k], specific_force=drive.force[k], heading=None)
        out.append((float(t), "imu", imu_from_measurement(m, time_from_seconds(float(t)), frame)))
    out.sort(key=lambda x: x[0])
    return [(topic, msg) for _, topic, msg in out]

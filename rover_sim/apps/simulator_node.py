"""``simulator``: publishes the reference traverse (or a traverse scenario) as sensor topics.

At construction the truth is computed up front (:func:`run_traverse`) and the noisy sensor
samples drawn (:func:`sample_measurements`, ``seed``). Then one epoch per 60 s of sim time,
each stamped with the sim time ``t_k``:

* ``/clock`` (rosgraph_msgs/Clock) = ``t_k`` first — the simulator owns the clock (it does not
  itself use sim time: its timers run on the steady clock);
* ``joint_states`` (sensor_msgs/JointState, contract of :mod:`rover_slip_loc.ros.conversions`;
  wheel angles integrated from the sampled rates; ``effort`` = the drive wheels' torques [N m]
  when the sensor set has a torque sensor, e.g. ``paper_torque``, else empty);
* ``imu/data`` (sensor_msgs/Imu, covariances from :class:`SensorNoise`);
* ``ground_truth/odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, zero covariance).

Pacing (nothing is lost, by default): publishing starts once joint_states and imu/data have
``wait_for_subscribers`` matched subscriptions (default 1; and ground_truth/odom one); then
an epoch goes out only while fewer than ``max_in_flight`` (default 10) are unanswered by the
estimator's ``odometry/slip_corrected`` (:class:`~rover_slip_loc.ros.pacing.InFlightWindow`;
no estimator running: no window). Publishers are reliable keep-all. ``real_time_factor`` > 0
also spaces the epochs 60 / factor wall seconds apart; 0 (default) goes as fast as the
estimator answers. ``max_in_flight: 0`` with ``real_time_factor: 0`` is the explicit "as fast
as possible" mode (a burst: the estimator's input depth must hold it). At the end the node
waits (at most 5 s) for the reliable acknowledgements, then sets ``finished``: ``main`` exits
with ``exit_at_end`` and idles otherwise. SIGINT/SIGTERM end it cleanly (exit 0).

Sensor rate (``joint_states_rate_hz`` / ``imu_rate_hz`` > 0; both 0, the default, is the 60 s
contract above, bit for bit). The streams of :class:`~rover_sim.world.sensors.SensorStreamSampler`
(each at its rate with its own random phase, ``stamp_jitter_s``, ``encoder_ticks_per_rev``,
``message_loss_probability``; per-sample noise so that the 60 s means keep METHOD §7's sigmas,
``config/sensor_sets.yaml``, each period's mean noise the 60 s contract's of the same ``seed``;
a stream at rate 0 stays at the contract's 60 s samples), drawn
one 60 s period at a time. All topics go out in stamp order, interleaved by stamp; ``/clock`` is
published before every message stamped later than the last clock (monotonic, never behind a
message); ``ground_truth/odom`` at every joint_states stamp and at every period end ``t_k`` (the
estimator's output stamps, which ``evaluate`` matches exactly), the model's state there
(:func:`~rover_sim.world.sensors.model_state_at`). ``imu_qos: best_effort`` publishes imu/data with
SensorDataQoS, as a real IMU driver (subscribers must then accept best effort, e.g. the
estimator's default ``imu_qos: best_effort``; a burst can lose messages: use ``real_time_factor``).
An *epoch* is then a 60 s period: :meth:`publish_next` publishes the next period's messages,
``max_epochs`` counts periods. Pacing by period: period ``k`` counts as out (in the window)
only once period ``k+1`` is published, since an estimator integrating the streams
(:class:`~rover_slip_loc.estimation.periods.PeriodIntegrator`) closes period ``k`` only on a
sample beyond ``t_k``; so every period in flight can be answered from what is out, and an
estimator publishing one output per period cannot deadlock the window, whatever
``max_in_flight`` >= 1. ``real_time_factor`` > 0 spreads the messages: every 10 ms of wall time
sim time advances by ``0.01 * real_time_factor`` s (held while the window is closed); 0 sends
period after period as the window allows, at most 1000 messages (and their /clock) per 5 ms
timer tick (the executor runs in between). The window counts periods, not messages: a
subscriber that does not keep up must hold ``max_in_flight + 1`` periods of its topic in its
history (12,000 imu/data messages per period at 200 Hz, against the estimator's default
``input_depth`` of 2000; a KEEP_ALL subscription of rmw_fastrtps took 5000 per topic between
spins and lost the rest), else pace with ``real_time_factor``.

In-process: construct with ``autostart=False`` and call :meth:`publish_next` to step.
"""
from __future__ import annotations

import math
import sys
from types import SimpleNamespace

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange
from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState

from rover_slip_loc.physics.config import load_rover
from rover_slip_loc.errors import RoverSlipLocError
from rover_slip_loc.estimation.inputs import contract_wheel_angles
from rover_slip_loc.ros.pacing import DEFAULT_ACK_TOPIC, DEFAULT_MAX_IN_FLIGHT, InFlightWindow
from rover_slip_loc.ros.run import declare_read_only, run_node
from rover_slip_loc.ros.conversions import imu_from_measurement, joint_state_from_measurement, quaternion_from_euler, time_from_seconds
from rover_slip_loc.physics.rover_model import VEHICLE_MODELS
from rover_slip_loc.physics.config import check_choice
from rover_sim.world.sensors import (DEFAULT_SENSOR_SET, MAX_RATE_HZ, SensorNoise, SensorStreamSampler, load_sensor_set, model_state_at,
                                sample_measurements)
from rover_sim.world.traverse import TraverseConfig, run_traverse

NODE_NAME = "simulator"
QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
FAST_PAUSE_S = 0.005  # wall pause per epoch with real_time_factor 0
WAIT_TICK_S = 0.05
ACK_TIMEOUT_S = 5.0
SENSOR_TICK_S = 0.01  # wall period of the sensor-rate timer with real_time_factor > 0
RCLError = _rclpy.RCLError  # what a publish the middleware refuses raises (rclpy has no public name for it)
SENSOR_BATCH = 1000  # at most this many messages (each with its /clock) per timer tick at sensor rate, real_time_factor 0
IMU_QOS = ("reliable", "best_effort")


def imu_covariances(noise: SensorNoise, gravity: float, *, imu_rate_hz: float = 0.0, period_s: float = 60.0) -> dict[str, list[float]]:
    """Imu covariances (row-major 3x3) from the sensor noise: roll/pitch from the tilt error
    (white noise plus the sinusoidal drift's variance), yaw from the heading noise; the yaw-rate
    noise on all three rates; the specific force's error from the tilt error times g. Epochs
    without a heading (no heading sensor, or between fixes) get ``orientation_covariance[0] = -1``
    from :func:`imu_from_measurement` instead ("not provided", REP 145). ``imu_rate_hz`` > 0: the
    covariances of one sample at that rate, the white parts times ``f T`` (``T = period_s``;
    METHOD §7: the 60 s means keep the set's sigmas)."""
    white = imu_rate_hz * period_s if imu_rate_hz > 0.0 else 1.0
    tilt_var = math.radians(noise.tilt_noise_deg) ** 2 * white + 0.5 * math.radians(noise.tilt_drift_deg) ** 2
    heading_var = math.radians(noise.heading_sigma_deg or 0.0) ** 2  # unused without a heading sensor
    rate_var = math.radians(noise.yaw_rate_sigma_degps) ** 2 * white
    accel_var = gravity**2 * tilt_var
    return {
        "orientation_covariance": np.diag([tilt_var, tilt_var, heading_var]).ravel().tolist(),
        "angular_velocity_covariance": np.diag([rate_var] * 3).ravel().tolist(),
        "linear_acceleration_covariance": np.diag([accel_var] * 3).ravel().tolist(),
    }


def _int_range(low: int, high: int) -> dict:
    return {"integer_range": [IntegerRange(from_value=low, to_value=high, step=1)]}


def _float_range(low: float, high: float) -> dict:
    return {"floating_point_range": [FloatingPointRange(from_value=low, to_value=high, step=0.0)]}


PARAMETERS = (  # name, default, description, descriptor ranges; all read once at start-up (read-only)
    ("scenario", "", "traverse scenario file (kind: traverse); empty = config/scenarios/reference_traverse.yaml", {}),
    ("seed", 1, "seed of the sensor noise", _int_range(0, 2**31 - 1)),
    ("real_time_factor", 0.0, "sim seconds per wall second; 0 = as fast as the subscribers take them",
     {"floating_point_range": [FloatingPointRange(from_value=0.0, to_value=1e6, step=0.0)]}),
    ("wait_for_subscribers", 1, "publish only once joint_states and imu/data have this many matched subscriptions "
     "(and ground_truth/odom one)", _int_range(0, 100)),
    ("max_in_flight", DEFAULT_MAX_IN_FLIGHT, f"at most this many epochs unanswered on {DEFAULT_ACK_TOPIC} "
     "(the estimator's output); 0 = as fast as possible", _int_range(0, 1_000_000)),
    ("max_epochs", 0, "publish at most this many epochs (0 = the whole traverse), for short runs", _int_range(0, 1_000_000)),
    ("sensor_set", DEFAULT_SENSOR_SET, "sensor set of config/sensor_sets.yaml (paper: no heading sensor, "
     "Imu.orientation_covariance[0] = -1, no torques, empty JointState.effort; paper_torque: drive torques in effort)", {}),
    ("exit_at_end", True, "exit when the traverse is published (else idle)", {}),
    ("truth_model", "paper", "vehicle model of the simulated world: paper (one wheel rate, slip against the rover's "
     "speed) or per_wheel (per-wheel slip, electronic differential); the slip estimator assumes paper", {}),
    ("odom_frame", "odom", "frame_id of ground_truth/odom", {}),
    ("base_frame", "base_link", "child_frame_id of ground_truth/odom and frame_id of the sensors", {}),
    ("joint_states_rate_hz", 0.0, "joint_states rate [Hz] (and ground_truth/odom's); 0 = the 60 s contract: one JointState "
     "per period, co-stamped with the Imu, carrying the period means", _float_range(0.0, MAX_RATE_HZ)),
    ("imu_rate_hz", 0.0, "imu/data rate [Hz]; 0 = the 60 s contract", _float_range(0.0, MAX_RATE_HZ)),
    ("stamp_jitter_s", 0.0, "sigma of the Gaussian jitter of each sensor-rate stamp [s] (clipped to 0.45 of the "
     "sample interval); the 60 s contract is never jittered", _float_range(0.0, 1.0)),
    ("encoder_ticks_per_rev", 0, "wheel encoder resolution: sensor-rate wheel angles rounded to 2 pi / ticks [rad]; "
     "0 = not quantised", _int_range(0, 1_000_000_000)),
    ("message_loss_probability", 0.0, "each sensor-rate joint_states and imu/data sample is dropped with this "
     "probability (seeded); the 60 s contract loses nothing", _float_range(0.0, 0.99)),
    ("imu_qos", "reliable", "imu/data QoS: reliable (keep-all, as the other topics) or best_effort (SensorDataQoS, as a "
     "real IMU driver; subscribers must accept best effort)", {}),
)


class SimulatorNode(Node):
    """The ``simulator`` node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME, *, autostart: bool = True, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, default, description, ranges in PARAMETERS:
            declare_read_only(self, name, default, description, **ranges)
        p = self.get_parameter
        scenario = str(p("scenario").value)
        self.seed = int(p("seed").value)
        self.real_time_factor = float(p("real_time_factor").value)
        self.wait_for_subscribers = int(p("wait_for_subscribers").value)
        self.exit_at_end = bool(p("exit_at_end").value)
        self.odom_frame = str(p("odom_frame").value)
        self.base_frame = str(p("base_frame").value)

        rover = load_rover()
        cfg = TraverseConfig.load(scenario or None)
        truth_model = check_choice("truth_model", p("truth_model").value, VEHICLE_MODELS)
        self.run = run_traverse(rover, cfg, vehicle_model=truth_model)
        self.trajectory = self.run.trajectory
        noise = load_sensor_set(str(p("sensor_set").value))
        self.measurements = sample_measurements(self.trajectory, noise, self.seed, rover.wheel_radius, rover.gravity)
        max_epochs = int(p("max_epochs").value)
        if max_epochs:
            self.measurements = self.measurements[:max_epochs]
        self._imu_cov = imu_covariances(noise, rover.gravity)
        t = self.trajectory.t[: len(self.measurements)]
        self.joint_rate = float(p("joint_states_rate_hz").value)
        self.imu_rate = float(p("imu_rate_hz").value)
        self.sensor_rate = self.joint_rate > 0.0 or self.imu_rate > 0.0
        imu_qos = check_choice("imu_qos", p("imu_qos").value, IMU_QOS)
        if self.sensor_rate:
            self.sampler = SensorStreamSampler(
                self.trajectory, noise, self.seed, rover.wheel_radius, rover.gravity, joint_rate_hz=self.joint_rate,
                imu_rate_hz=self.imu_rate, stamp_jitter_s=float(p("stamp_jitter_s").value),
                encoder_ticks_per_rev=int(p("encoder_ticks_per_rev").value),
                loss_probability=float(p("message_loss_probability").value), end=float(t[-1]))
            self._imu_cov = imu_covariances(noise, rover.gravity, imu_rate_hz=self.imu_rate, period_s=self.sampler.period)
            self._events: list[tuple] = []  # the loaded period's messages, in stamp order
            self._cursor = 0
            self._loaded = -1  # index of the loaded period
            self._clock_s = -math.inf  # the last /clock published [s]
            self._backed_off = False  # a publish was refused once (logged once)
            self._sim_target = 0.0  # real_time_factor > 0: sim time published up to [s]
            self.published = {"/clock": 0, "joint_states": 0, "imu/data": 0, "ground_truth/odom": 0}
        self.wheel_angles = contract_wheel_angles(self.measurements)
        self.index = 0
        self.finished = False
        self.get_logger().info(
            f"traverse {scenario or 'reference_traverse'}: {len(t)} epochs over {t[-1] / 3600.0:.2f} h, "
            f"sensor set {noise.name}, sensor noise seed {self.seed}, real_time_factor {self.real_time_factor:g}"
            + (f"; sensor rate: joint_states {self.joint_rate:g} Hz, imu/data {self.imu_rate:g} Hz ({imu_qos}), "
               f"stamp jitter {self.sampler.meta['stamp_jitter_s']:g} s, encoder ticks {self.sampler.ticks}, "
               f"message loss {self.sampler.loss:g}, stream seeds [{self.seed}, id]" if self.sensor_rate else "")
        )

        self.window = InFlightWindow(self, int(p("max_in_flight").value))
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", QOS)
        self.joint_pub = self.create_publisher(JointState, "joint_states", QOS)
        self.imu_pub = self.create_publisher(Imu, "imu/data", QOS if imu_qos == "reliable" else qos_profile_sensor_data)
        self.truth_pub = self.create_publisher(Odometry, "ground_truth/odom", QOS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = 60.0 / self.real_time_factor if self.real_time_factor > 0.0 else FAST_PAUSE_S
        if self.sensor_rate and self.real_time_factor > 0.0:
            period = SENSOR_TICK_S
        self._timer = self.create_timer(period, self._tick, clock=self._steady, autostart=False)
        self._wait_timer = self.create_timer(WAIT_TICK_S, self._wait_tick, clock=self._steady, autostart=autostart)

    @property
    def epochs(self) -> int:
        return len(self.measurements)

    def subscribers_ready(self) -> bool:
        n = self.wait_for_subscribers
        sensors = all(pub.get_subscription_count() >= n for pub in (self.joint_pub, self.imu_pub))
        return sensors and self.truth_pub.get_subscription_count() >= min(n, 1)  # the truth has one reader, a recorder

    def _wait_tick(self) -> None:
        if self.subscribers_ready():
            self._wait_timer.cancel()
            self._timer.reset()
            self._tick()

    def _tick(self) -> None:
        if self.sensor_rate:
            self._sensor_tick()
            return
        if not self.window.open():
            return  # the estimator has not answered enough of the epochs out
        if not self.publish_next():
            self._timer.cancel()

    def publish_next(self) -> bool:
        """Publish the next epoch (/clock first); False (and nothing published) at the end.
        At sensor rate: the next 60 s period's messages, in stamp order."""
        if self.index >= self.epochs:
            self._finish()
            return False
        if self.sensor_rate:
            self._load()
            if self._publish_until(math.inf):  # else refused by a full writer: the rest on the next call
                self._complete_period()
            return True
        k = self.index
        m = self.measurements[k]
        stamp = time_from_seconds(m.stamp)
        self.clock_pub.publish(ClockMsg(clock=stamp))
        js = joint_state_from_measurement(m, self.wheel_angles[k], stamp)
        js.header.frame_id = self.base_frame
        self.joint_pub.publish(js)
        self.imu_pub.publish(imu_from_measurement(m, stamp, self.base_frame, **self._imu_cov))
        self.truth_pub.publish(self.truth(k, stamp))
        self.window.note_published()
        self.index += 1
        if self.index >= self.epochs:
            self._finish()
        return True

    def truth(self, k: int, stamp=None) -> Odometry:
        """The true pose and body velocity at epoch ``k``."""
        tr = self.trajectory
        return self._odometry(stamp if stamp is not None else time_from_seconds(float(tr.t[k])),
                              tr.x[k], tr.y[k], tr.psi[k], tr.u[k], tr.v[k], tr.r[k])

    def _odometry(self, stamp, x, y, psi, u, v, r) -> Odometry:
        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = self.odom_frame
        msg.child_frame_id = self.base_frame
        msg.pose.pose.position.x = float(x)
        msg.pose.pose.position.y = float(y)
        msg.pose.pose.orientation = quaternion_from_euler(0.0, 0.0, float(psi))
        msg.twist.twist.linear.x = float(u)
        msg.twist.twist.linear.y = float(v)
        msg.twist.twist.angular.z = float(r)
        return msg

    # -- sensor rate --------------------------------------------------------------------------

    def _load(self) -> None:
        """Draw period ``index``'s samples (stamps in ``(t_{k-1}, t_k]``) and order its messages:
        by stamp, then /clock-first order joint_states, imu/data, ground_truth/odom."""
        k = self.index
        if self._loaded == k:
            return
        t_k = float(self.trajectory.t[k])
        streams = self.sampler.take(t_k)
        w, m = streams.wheels, streams.imu
        truth_t = np.unique(np.concatenate([w.stamp, [t_k]]))
        truth = model_state_at(self.trajectory, truth_t, stages=self.sampler.stages)
        events = [(float(s), 0, i) for i, s in enumerate(w.stamp)] + [(float(s), 1, i) for i, s in enumerate(m.stamp)]
        events += [(float(s), 2, i) for i, s in enumerate(truth_t)]
        events.sort()
        self._events, self._cursor, self._loaded = events, 0, k
        self._streams, self._truth = streams, truth

    def _publish_until(self, until: float, limit: int | None = None) -> bool:
        """Publish the loaded period's messages stamped up to ``until`` (at most ``limit`` of
        them); whether all are out."""
        events = self._events
        stop = len(events) if limit is None else min(len(events), self._cursor + limit)
        while self._cursor < stop and events[self._cursor][0] <= until:
            try:
                self._publish_event(*events[self._cursor])
            except RCLError as exc:
                # Back-pressure: a reliable keep-all writer whose history is full refuses the
                # message; it goes out on a later tick, once the readers have taken some.
                if not self._backed_off:
                    self.get_logger().warning(f"publishing waits for the subscribers ({exc}); retried on the next tick")
                self._backed_off = True
                return False
            self._cursor += 1
        return self._cursor >= len(events)

    def _publish_event(self, s: float, kind: int, i: int) -> None:
        """One message of the loaded period (``kind`` 0 joint_states, 1 imu/data, 2 the truth),
        its /clock first where its stamp is new."""
        w, m, tr = self._streams.wheels, self._streams.imu, self._truth
        stamp = time_from_seconds(s)
        if s > self._clock_s:
            self.clock_pub.publish(ClockMsg(clock=stamp))
            self._clock_s = s
            self.published["/clock"] += 1
        if kind == 0:
            sample = w[i]
            js = joint_state_from_measurement(
                SimpleNamespace(wheel_rates=sample.velocities, steer=sample.steer, wheel_torques=sample.torques), sample.angles, stamp)
            js.header.frame_id = self.base_frame
            self.joint_pub.publish(js)
            self.published["joint_states"] += 1
        elif kind == 1:
            sample = m[i]
            fake = SimpleNamespace(yaw_rate=sample.yaw_rate, specific_force=sample.specific_force, heading=sample.heading)
            self.imu_pub.publish(imu_from_measurement(fake, stamp, self.base_frame, **self._imu_cov))
            self.published["imu/data"] += 1
        else:
            self.truth_pub.publish(self._odometry(stamp, tr.x[i], tr.y[i], tr.psi[i], tr.u[i], tr.v[i], tr.r[i]))
            self.published["ground_truth/odom"] += 1

    def _complete_period(self) -> None:
        """Period ``index`` is out: the one before it can now be closed by the estimator (window)."""
        if self.index >= 1:
            self.window.note_published()
        self.index += 1
        if self.index >= self.epochs:
            self._finish()

    def _sensor_tick(self) -> None:
        """The sensor-rate timer. A period starts only while the window is open. real_time_factor
        0: up to ``SENSOR_BATCH`` messages per tick, period after period; > 0: sim time advances
        by ``SENSOR_TICK_S * real_time_factor`` per tick, the messages up to it go out (sim time
        is held while the window is closed)."""
        spread = self.real_time_factor > 0.0
        if spread:
            self._sim_target += SENSOR_TICK_S * self.real_time_factor
        budget = SENSOR_BATCH
        while self.index < self.epochs and (spread or budget > 0):
            if self._loaded != self.index:
                if not self.window.open():
                    if spread:
                        self._sim_target = min(self._sim_target, float(self.trajectory.t[self.index - 1]) if self.index else 0.0)
                    return
                self._load()
            t_k = float(self.trajectory.t[self.index])
            before = self._cursor
            if spread:
                if not (self._publish_until(self._sim_target) and self._sim_target >= t_k):
                    return
            else:
                done = self._publish_until(math.inf, budget)
                budget -= self._cursor - before
                if not done:
                    return
            self._complete_period()
        if self.index >= self.epochs:
            self._timer.cancel()

    def _finish(self) -> None:
        if self.finished:
            return
        for pub in (self.clock_pub, self.joint_pub, self.imu_pub, self.truth_pub):
            if pub.get_subscription_count() and not pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)):
                self.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged within {ACK_TIMEOUT_S:g} s")
        self.finished = True
        rates = ""
        if self.sensor_rate:
            rates = " (" + ", ".join(f"{n} {topic}" for topic, n in self.published.items()) + f"; dropped {self.sampler.dropped})"
        self.get_logger().info(f"traverse published: {self.epochs} epochs" + rates + ("" if self.exit_at_end else "; idling"))


HELP = """usage: simulator [--ros-args -p NAME:=VALUE ...]

Publish a simulated traverse (default config/scenarios/reference_traverse.yaml) as /clock,
joint_states, imu/data and ground_truth/odom, one epoch per 60 s of sim time (or, with
joint_states_rate_hz / imu_rate_hz > 0, at those rates), paced so that the estimator loses
nothing; exits at the end (exit_at_end).

parameters (read-only):
""" + "".join(f"  {name:<21} {description} (default {default!r})\n" for name, default, description, _ in PARAMETERS)


def main(args: list[str] | None = None) -> int:
    """Run ``simulator``: publish the traverse, then exit (``exit_at_end``) or idle; SIGINT and
    SIGTERM end it with exit code 0."""
    return run_node(NODE_NAME, SimulatorNode, args, until=lambda node: node.finished and node.exit_at_end,
                    errors=(RoverSlipLocError,), own_signals=True, help_text=HELP)


if __name__ == "__main__":
    sys.exit(main())

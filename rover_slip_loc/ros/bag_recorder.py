"""``bag_recorder``: records topics into a rosbag2 directory (MCAP), like ``ros2 bag record``.

For each requested topic the recorder polls the ROS graph until a publisher of it appears,
takes the type from the graph, records the publishers' offered QoS in the bag, and subscribes
with ``raw=True`` so that the CDR bytes go into the bag unchanged. The subscription QoS is
compatible with every publisher and loses nothing: keep-all history, reliable if all
publishers are reliable (else best effort), transient-local if all publishers are (so their
latched history is recorded too; else volatile). A publisher that appears later with an
incompatible QoS is not recorded (rclpy warns about the incompatible QoS).

The timestamp of a bag message is its *receive* time on the node clock: with
``use_sim_time`` the simulation time of the last ``/clock`` message, else the system time.

Durability: the bag is closed cleanly (summary, index, ``metadata.yaml``) on SIGINT and
SIGTERM; messages already received by DDS but not yet handled are written first. After a
SIGKILL at most the last sensor epoch, or the last ``flush_period`` seconds, are lost and
``python -m rover_slip_loc.bags recover <bag>`` writes the rest into a new, complete bag (see
:mod:`rover_slip_loc.bags.recover`). A topic is written to the file (its schema and channel)
as soon as its publisher is found, so a recording stopped or killed before a topic's first
message still holds the topic, with 0 messages.

I/O errors (disk full, file size limit): the recorder publishes one ERROR status on
``/diagnostics`` naming the bag, the file, the error and how much reached the disk, then stops:
the error propagates out of the executor, ``main()`` logs it in one line and exits 1. What
reached the disk is recoverable as after a SIGKILL.

In-process use: :class:`BagRecorder` records through any node;
:class:`BagRecorderNode` is the node with parameters, to add to an executor.
"""
from __future__ import annotations

import importlib
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterType
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.subscription import Subscription

from rover_slip_loc.bags import BagWriter
from rover_slip_loc.errors import BagError, BagWriteError
from rover_slip_loc.ros.run import declare_read_only, run_node

NODE_NAME = "bag_recorder"
DEFAULT_TOPICS = (
    "joint_states",
    "imu/data",
    "ground_truth/odom",
    "odometry/slip_corrected",
    "odometry/wheel_imu",
    "wheel_slip",
    "/diagnostics",
    "/clock",
)
DEFAULT_OUTPUT = "bags/recording"
DEFAULT_FLUSH_PERIOD_S = 1.0
DISCOVERY_PERIOD_S = 0.1
DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
REPORT_WAIT_S = 2.0
"""How long a failing recorder waits for a /diagnostics subscriber and its acknowledgement."""


def message_class(msgtype: str) -> type:
    """The Python class of a ROS 2 type name such as ``sensor_msgs/msg/JointState``."""
    package, _, name = msgtype.rpartition("/")
    try:
        module = importlib.import_module(package.replace("/", "."))
        return getattr(module, name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f"message type {msgtype!r} is not installed for Python") from None


def _duration_as_dict(duration: Any) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def offered_qos_as_dict(qos: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile as rosbag2 (metadata version 9) records an offered profile."""
    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _duration_as_dict(qos.deadline),
        "lifespan": _duration_as_dict(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _duration_as_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def recording_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """A subscription QoS compatible with all ``offered`` profiles that drops nothing."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class BagRecorder:
    """Records ``topics`` seen by ``node`` into a new bag at ``output``.

    The bag is opened at once (:class:`~rover_slip_loc.errors.BagError` if ``output`` exists
    and ``overwrite`` is false); topics are subscribed as their publishers appear. Call
    :meth:`close` (idempotent) before destroying the node. Timers run on the steady clock, so
    discovery and flushing work before the first ``/clock`` message of a sim-time node.
    """

    def __init__(
        self,
        node: Node,
        output: str | Path = DEFAULT_OUTPUT,
        topics: Sequence[str] = DEFAULT_TOPICS,
        *,
        overwrite: bool = False,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        **writer_options: Any,
    ) -> None:
        """Open the bag and start looking for the topics' publishers; ``writer_options``
        (``compression``, ``max_bagfile_size``, ``max_bagfile_duration_s``, ...) go to
        :class:`~rover_slip_loc.bags.BagWriter`."""
        if isinstance(topics, str) or not topics:
            raise BagError(f"topics must be a non-empty list of topic names, not {topics!r}")
        if not flush_period_s > 0.0:
            raise BagError(f"flush_period_s must be > 0, not {flush_period_s!r}")
        self._node = node
        self._logger = node.get_logger()
        self._lock = threading.Lock()
        self._closed = False
        self._pending = {node.resolve_topic_name(name): name for name in topics}
        self._subscriptions: dict[str, Subscription] = {}
        self._writer = BagWriter(Path(output), overwrite=overwrite, **writer_options).open()
        self._callback_group = ReentrantCallbackGroup()
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._failure_reported = False
        self._flush_timer = node.create_timer(
            flush_period_s, self._flush, clock=self._steady_clock
        )
        self._discovery_timer = node.create_timer(
            DISCOVERY_PERIOD_S, self._discover, clock=self._steady_clock
        )
        self._logger.info(
            f"recording into {self._writer.path}: waiting for {', '.join(sorted(self._pending))}"
        )
        self._discover()

    @property
    def output(self) -> Path:
        """The bag directory."""
        return self._writer.path

    @property
    def recorded_topics(self) -> dict[str, str]:
        """Topic -> type of the topics subscribed (recorded) so far."""
        return self._writer.topics

    @property
    def waiting_topics(self) -> list[str]:
        """The requested topics whose publishers have not appeared (or were refused)."""
        with self._lock:
            return sorted(self._pending)

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic -> messages written so far."""
        return self._writer.message_counts


    def _discover(self) -> None:
        with self._lock:
            if self._closed:
                return
            for topic in sorted(self._pending):
                self._try_subscribe(topic)
            if not self._pending:
                self._discovery_timer.cancel()

    def _try_subscribe(self, topic: str) -> None:
        publishers = self._node.get_publishers_info_by_topic(topic)
        if not publishers:
            return
        types = sorted({info.topic_type for info in publishers})
        if len(types) != 1:
            self._refuse(topic, f"publishers disagree on its type: {', '.join(types)}")
            return
        offered = [info.qos_profile for info in publishers]
        try:
            msg_class = message_class(types[0])
            self._writer.add_topic(
                topic,
                types[0],
                [offered_qos_as_dict(qos) for qos in offered],
                type_hash=str(publishers[0].topic_type_hash),
            )
        except BagError as exc:
            self._refuse(topic, str(exc))
            return
        qos = recording_qos(offered)
        self._subscriptions[topic] = self._node.create_subscription(
            msg_class,
            topic,
            # also while closing: until the bag is closed, nothing is lost
            lambda data, name=topic: self._write(name, data),
            qos,
            callback_group=self._callback_group,
            raw=True,
        )
        del self._pending[topic]
        self._logger.info(
            f"recording {topic} ({types[0]}, {qos.reliability.name.lower()}, "
            f"{qos.durability.name.lower()})"
        )

    def _refuse(self, topic: str, reason: str) -> None:
        del self._pending[topic]
        self._logger.error(f"not recording {topic}: {reason}")

    def _write(self, topic: str, data: bytes) -> None:
        stamp = self._node.get_clock().now().nanoseconds
        try:
            self._writer.write_raw(topic, stamp, data)
        except BagWriteError as exc:
            self._stop_on_write_error(exc)
        except BagError:
            if not self._writer.is_open:  # closed under our feet: shutting down
                return
            raise

    def _flush(self) -> None:
        try:
            self._writer.flush()
        except BagWriteError as exc:
            self._stop_on_write_error(exc)

    def _stop_on_write_error(self, error: BagWriteError) -> None:
        """Report an I/O error on /diagnostics, then raise it (once: later writes are dropped,
        the writer refuses them while the error is on its way out of the executor)."""
        if self._failure_reported:
            return
        self._failure_reported = True
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR, name=f"{self._node.get_name()}: bag",
            message=f"recording stopped: {error.details['error']}",
            values=[KeyValue(key=key, value=value) for key, value in error.details.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        publisher = self._node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        deadline = time.monotonic() + REPORT_WAIT_S  # a new publisher needs its subscribers
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        publisher.publish(array)
        publisher.wait_for_all_acked(Duration(seconds=REPORT_WAIT_S))
        raise error

    def _drain(self) -> None:
        """Write the messages that DDS has received but the executor has not handled yet."""
        for topic, subscription in self._subscriptions.items():
            while True:
                try:
                    with subscription.handle:
                        taken = subscription.handle.take_message(
                            subscription.msg_type, subscription.raw
                        )
                except Exception:  # noqa: BLE001 - destroyed handle: nothing more to take
                    break
                if taken is None:
                    break
                self._write(topic, taken[0])

    def close(self) -> None:
        """Stop recording and close the bag (summary and ``metadata.yaml``). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for timer in (self._discovery_timer, self._flush_timer):
            timer.cancel()
            self._node.destroy_timer(timer)
        self._drain()
        for subscription in self._subscriptions.values():
            self._node.destroy_subscription(subscription)
        self._writer.close()
        if self._writer.failure is not None:
            self._logger.info(f"left {self._writer.path} as the I/O error left it (recoverable)")
        else:
            counts = ", ".join(f"{name}: {n}" for name, n in sorted(self.message_counts.items()))
            self._logger.info(f"closed bag {self._writer.path} ({counts or 'no messages'})")
        if self._pending:
            self._logger.warning(f"never saw a publisher of {', '.join(sorted(self._pending))}")


class BagRecorderNode(Node):
    """The ``bag_recorder`` node: a :class:`BagRecorder` configured by parameters.

    Parameters: ``topics`` (string array), ``output`` (bag directory), ``overwrite`` (bool),
    ``flush_period`` (s, wall clock), ``max_bagfile_size`` (bytes), ``max_bagfile_duration``
    (s, bag time), ``compression`` (``none``/``zstd``). Destroying the node closes the bag.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        """Create the node (``kwargs`` go to :class:`rclpy.node.Node`) and open the bag."""
        super().__init__(node_name, **kwargs)
        self.recorder: BagRecorder | None = None
        topics = declare_read_only(
            self, "topics", list(DEFAULT_TOPICS),
            "Topics to record (relative names are resolved in the node's namespace); "
            "each is subscribed when its first publisher appears.",
            type=ParameterType.PARAMETER_STRING_ARRAY,
        )
        output = declare_read_only(
            self, "output", DEFAULT_OUTPUT, "Bag directory to create (rosbag2, MCAP storage).",
            type=ParameterType.PARAMETER_STRING,
        )
        overwrite = declare_read_only(
            self, "overwrite", False, "Replace an existing bag directory at `output`.",
            type=ParameterType.PARAMETER_BOOL,
        )
        flush_period = declare_read_only(
            self, "flush_period", DEFAULT_FLUSH_PERIOD_S,
            "Wall-clock period [s] of writing buffered messages to the file; at most this "
            "much (or the last sensor epoch) is lost if the recorder is killed.",
            type=ParameterType.PARAMETER_DOUBLE,
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)],
        )
        max_size = declare_read_only(
            self, "max_bagfile_size", 0,
            "Start a new MCAP file once the current one has this many bytes, like "
            "`ros2 bag record -b`; 0 = never, else >= 1024.",
            type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=2**62, step=1)],
        )
        max_duration = declare_read_only(
            self, "max_bagfile_duration", 0.0,
            "Start a new MCAP file for a message more than this many seconds (bag time) after "
            "the first one of the current file, like `ros2 bag record -d`; 0 = never.",
            type=ParameterType.PARAMETER_DOUBLE,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0e9)],
        )
        compression = declare_read_only(
            self, "compression", "none", "MCAP chunk compression: none or zstd.",
            type=ParameterType.PARAMETER_STRING,
        )
        try:
            self.recorder = BagRecorder(
                self, output, list(topics), overwrite=overwrite, flush_period_s=flush_period,
                compression=compression, max_bagfile_size=max_size,
                max_bagfile_duration_s=max_duration,
            )
        except BagError:
            super().destroy_node()
            raise

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        if self.recorder is not None:
            self.recorder.close()
        super().destroy_node()


HELP = f"""usage: bag_recorder [--ros-args -p NAME:=VALUE ...]

Record topics into a rosbag2 directory (MCAP storage) until SIGINT or SIGTERM.

parameters:
  topics        string array, default {list(DEFAULT_TOPICS)}
  output        bag directory to create, default {DEFAULT_OUTPUT!r}
  overwrite     replace an existing bag directory, default false
  flush_period  wall-clock seconds between writes to the file, default {DEFAULT_FLUSH_PERIOD_S}
  use_sim_time  stamp messages with the /clock time, default false
  max_bagfile_size      bytes per MCAP file before a new one (like -b), default 0 (no split)
  max_bagfile_duration  seconds of bag time per MCAP file (like -d), default 0 (no split)
  compression   MCAP chunk compression, none or zstd, default none

exit status: 0 after SIGINT/SIGTERM (bag closed); 1 on an error, e.g. a full disk (reported
on /diagnostics first; the bag on disk is then repaired with
`python -m rover_slip_loc.bags recover BAG`).
"""


def main(args: list[str] | None = None) -> int:
    """Run ``bag_recorder`` until SIGINT/SIGTERM, then close the bag; returns the exit code."""
    return run_node(
        NODE_NAME, BagRecorderNode, args, errors=(BagError,), error_status=1, fatal=False,
        own_signals=True, help_text=HELP,
    )


if __name__ == "__main__":
    sys.exit(main())

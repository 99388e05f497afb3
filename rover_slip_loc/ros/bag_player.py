"""``bag_player``: republishes a rosbag2 directory (MCAP), like ``ros2 bag play --clock``.

Every recorded message is published again as its raw CDR bytes (no deserialisation), in bag
order, on its recorded topic and type. Publishers are reliable with keep-all history, so the
player itself never drops a message, and transient-local where every recorded publisher
offered it (else volatile); a reliable publisher also serves best-effort subscribers.

``/clock`` (rosgraph_msgs/Clock) is published from the bag timestamps when ``publish_clock``
is true: before the messages of each bag timestamp, and, when ``rate > 0``, in between too
(every 0.1 s of wall time, interpolated). A recorded ``/clock`` topic is then not republished
(the player drives its own); with ``publish_clock`` false it is republished like any topic.

``rate`` is a sim-time speed factor: ``rate: 1.0`` replays in real time (for the 60 s contract
one epoch a minute), ``rate: 60.0`` sixty times faster. ``rate: 0.0`` (the default) replays as
fast as the estimator takes it, one bag timestamp (sensor epoch) per executor cycle: that
pacing (below) answers one 60 s epoch at a time; a sensor-rate bag (10-400 Hz) is replayed
with ``rate`` and ``max_in_flight: 0`` at what the estimator sustains (docs/pipeline.md). Pacing, so that nothing is lost by default: the player
starts once every played topic has ``wait_for_subscribers`` (default 1) subscriptions, and
an epoch goes out only while fewer than ``max_in_flight`` (default 10) are unanswered on the
estimator's ``odometry/slip_corrected`` (:class:`~rover_slip_loc.ros.pacing.InFlightWindow`;
open where no estimator runs, or where the bag's own ``odometry/slip_corrected`` is played).
``max_in_flight: 0`` is the explicit "as fast as possible" mode.

At the end of the bag the player waits (at most 5 s) until reliable subscribers acknowledged
everything, then finishes (the node process exits); with ``loop`` it starts again (``/clock``
jumps back to the start of the bag).

A bag that cannot be played -- missing, not a bag, damaged (a chunk CRC mismatch, a record
that does not parse) -- stops the player with one error line and exit status 2 before anything
is published: the bag is read through once when the player is built (a second pass over the
file, traded for not holding the bag in memory). ``python -m rover_slip_loc.bags recover``
repairs it.

In-process use: :class:`BagPlayer` plays through any node; :class:`BagPlayerNode` is the
node with parameters, to add to an executor; both have ``finished``.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from enum import Enum
from pathlib import Path
from typing import Any

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from rover_slip_loc.bags import TopicInfo, read_raw_messages, select_topics, topic_infos
from rover_slip_loc.errors import BagError
from rover_slip_loc.ros.pacing import DEFAULT_ACK_TOPIC, DEFAULT_MAX_IN_FLIGHT, InFlightWindow
from rover_slip_loc.ros.run import declare_read_only, run_node
from rover_slip_loc.ros.bag_recorder import message_class

NODE_NAME = "bag_player"
CLOCK_TOPIC = "/clock"
DEFAULT_BAG = "bags/recording"
MAX_RATE = 1.0e6
PACED_TICK_S = 0.01
CLOCK_PERIOD_S = 0.1
WAIT_TICK_S = 0.05
ACK_TIMEOUT_S = 5.0

Record = tuple[str, int, bytes]


class PlayerState(Enum):
    """Where the player is."""

    WAITING = "waiting for subscribers"
    PLAYING = "playing"
    FINISHED = "finished"


def replay_qos(info: TopicInfo) -> QoSProfile:
    """Publisher QoS for a recorded topic: reliable, keep-all, recorded durability."""
    offered = info.offered_qos_profiles
    latched = bool(offered) and all(q.get("durability") == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def clock_message(stamp_ns: int) -> ClockMsg:
    """A ``/clock`` message for a bag timestamp."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return ClockMsg(clock=Time(sec=sec, nanosec=nanosec))


class BagPlayer:
    """Plays the bag at ``bag`` through ``node`` (see the module docstring for the behaviour).

    Args:
        node: the node that owns the publishers and the timer.
        bag: the bag directory.
        rate: sim-time speed factor; 0 plays as fast as possible.
        topics: topics to play (default all); a topic not in the bag is an error.
        loop: start again at the end instead of finishing.
        publish_clock: publish ``/clock`` from the bag timestamps.
        wait_for_subscribers: before starting, wait until every replayed topic has at least
            this many matched subscriptions.
        max_in_flight: at most this many epochs unanswered by the estimator (0: no window).
        on_finished: called once when the player finishes.
    """

    def __init__(
        self,
        node: Node,
        bag: str | Path,
        *,
        rate: float = 0.0,
        topics: Sequence[str] | None = None,
        loop: bool = False,
        publish_clock: bool = True,
        wait_for_subscribers: int = 0,
        max_in_flight: int = DEFAULT_MAX_IN_FLIGHT,
        on_finished: Callable[[], None] | None = None,
    ) -> None:
        """Read the bag's topics, create the publishers and start the timer."""
        if not 0.0 <= rate <= MAX_RATE:  # also refuses NaN
            raise BagError(f"rate must be in [0, {MAX_RATE:g}], not {rate!r}")
        if wait_for_subscribers < 0:
            raise BagError(f"wait_for_subscribers must be >= 0, not {wait_for_subscribers}")
        self._node = node
        self._logger = node.get_logger()
        self._bag = Path(bag)
        self._rate = float(rate)
        self._loop = loop
        self._wait_for = int(wait_for_subscribers)
        self._on_finished = on_finished
        infos = topic_infos(self._bag)
        selected = select_topics(self._bag, infos, topics or None)
        if publish_clock:
            selected = [name for name in selected if name != CLOCK_TOPIC]
        self._topics = selected
        # Read the bag once before waiting for subscribers: a damaged bag (a CRC mismatch, a record
        # that does not parse) is refused with BagError now, not after half of it was published.
        for _ in read_raw_messages(self._bag, selected):
            pass
        self._publishers: dict[str, Publisher] = {
            name: node.create_publisher(
                message_class(infos[name].msgtype), name, replay_qos(infos[name])
            )
            for name in selected
        }
        self._clock_publisher = (
            node.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS) if publish_clock else None
        )
        if "/" + DEFAULT_ACK_TOPIC in selected and max_in_flight:
            self._logger.info(f"/{DEFAULT_ACK_TOPIC} is played from the bag: not paced by the estimator's answers")
            max_in_flight = 0
        self.window = InFlightWindow(node, max_in_flight)
        self._counts = dict.fromkeys(selected, 0)
        self._clock_count = 0
        self._messages: Iterator[Record] | None = None
        self._next: Record | None = None
        self._state = PlayerState.WAITING
        self._start_wall = 0.0
        self._start_stamp = 0
        self._last_clock_ns: int | None = None
        self._last_clock_wall = 0.0
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._play_timer = node.create_timer(
            0.0 if self._rate == 0.0 else PACED_TICK_S, self._tick,
            clock=self._steady_clock, autostart=False,
        )
        self._wait_timer = node.create_timer(WAIT_TICK_S, self._tick, clock=self._steady_clock)
        self._logger.info(
            f"playing {self._bag} ({', '.join(selected) or 'no topics'}), "
            f"rate {'as fast as possible' if self._rate == 0 else self._rate}"
        )

    # -- state --------------------------------------------------------------------------------


    @property
    def finished(self) -> bool:
        """Whether the whole bag was played (never true with ``loop``)."""
        return self._state is PlayerState.FINISHED

    @property
    def published_counts(self) -> dict[str, int]:
        """Topic -> messages published so far (over all loops)."""
        return dict(self._counts)

    def subscription_counts(self) -> dict[str, int]:
        """Topic -> subscriptions matched by the player's publisher (``/clock`` included)."""
        counts = {name: pub.get_subscription_count() for name, pub in self._publishers.items()}
        if self._clock_publisher is not None:
            counts[CLOCK_TOPIC] = self._clock_publisher.get_subscription_count()
        return counts


    # -- playing ------------------------------------------------------------------------------

    def _tick(self) -> None:
        if self._state is PlayerState.WAITING:
            self._wait_for_subscribers()
        elif self._state is PlayerState.PLAYING:
            if self._rate == 0.0:
                self._play_one_epoch()
            else:
                self._play_due()

    def _wait_for_subscribers(self) -> None:
        short = [
            name for name, publisher in self._publishers.items()
            if publisher.get_subscription_count() < self._wait_for
        ]
        if short:
            self._logger.info(
                f"waiting for {self._wait_for} subscriber(s) on {', '.join(short)}",
                throttle_duration_sec=5.0,
            )
            return
        self._start()

    def _start(self) -> None:
        self._messages = read_raw_messages(self._bag, self._topics) if self._topics else iter(())
        self._next = next(self._messages, None)
        self._start_wall = time.monotonic()
        self._start_stamp = self._next[1] if self._next is not None else 0
        self._last_clock_ns = None
        self._state = PlayerState.PLAYING
        self._wait_timer.cancel()
        if self._play_timer.is_canceled():
            self._play_timer.reset()

    def _publish_clock(self, stamp_ns: int) -> None:
        if self._clock_publisher is None or stamp_ns == self._last_clock_ns:
            return
        self._clock_publisher.publish(clock_message(stamp_ns))
        self._clock_count += 1
        self._last_clock_ns = stamp_ns
        self._last_clock_wall = time.monotonic()

    def _publish_epoch(self) -> None:
        """Publish ``/clock`` and all messages of the timestamp of ``self._next``."""
        assert self._next is not None and self._messages is not None
        stamp = self._next[1]
        self._publish_clock(stamp)
        while self._next is not None and self._next[1] == stamp:
            topic, _, data = self._next
            self._publishers[topic].publish(data)
            self._counts[topic] += 1
            self._next = next(self._messages, None)
        self.window.note_published()

    def _play_one_epoch(self) -> None:
        if self._next is None:
            self._end_of_bag()
            return
        if self.window.open():
            self._publish_epoch()

    def _play_due(self) -> None:
        now = time.monotonic()
        bag_now = self._start_stamp + int((now - self._start_wall) * self._rate * 1e9)
        while self._next is not None and self._next[1] <= bag_now and self.window.open():
            self._publish_epoch()
        if self._next is None:
            self._end_of_bag()
        elif now - self._last_clock_wall >= CLOCK_PERIOD_S:
            self._publish_clock(bag_now)

    def _end_of_bag(self) -> None:
        if self._loop:
            self._logger.info(f"end of {self._bag}: starting again")
            self._start()
            return
        for publisher in (*self._publishers.values(), self._clock_publisher):
            if publisher is not None and not publisher.wait_for_all_acked(
                Duration(seconds=ACK_TIMEOUT_S)
            ):
                self._logger.warning(f"{publisher.topic_name}: not all messages acknowledged")
        self._play_timer.cancel()
        self._state = PlayerState.FINISHED
        total = sum(self._counts.values())
        self._logger.info(f"finished {self._bag}: {total} messages, {self._clock_count} clock")
        if self._on_finished is not None:
            self._on_finished()

    def close(self) -> None:
        """Stop playing and release the bag and the publishers. Idempotent."""
        for timer in (self._wait_timer, self._play_timer):
            timer.cancel()
            self._node.destroy_timer(timer)
        if self._messages is not None and hasattr(self._messages, "close"):
            self._messages.close()
        self._messages = None
        for publisher in (*self._publishers.values(), self._clock_publisher):
            if publisher is not None:
                self._node.destroy_publisher(publisher)
        self._publishers.clear()
        self._clock_publisher = None


class BagPlayerNode(Node):
    """The ``bag_player`` node: a :class:`BagPlayer` configured by parameters.

    Parameters: ``bag``, ``rate``, ``topics``, ``loop``, ``publish_clock``,
    ``wait_for_subscribers``, ``max_in_flight``. Destroying the node stops the player.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        """Create the node (``kwargs`` go to :class:`rclpy.node.Node`) and start playing."""
        super().__init__(node_name, **kwargs)
        self.player: BagPlayer | None = None
        bag = declare_read_only(
            self, "bag", DEFAULT_BAG, "Bag directory to play (rosbag2, MCAP storage).",
            type=ParameterType.PARAMETER_STRING,
        )
        rate = declare_read_only(
            self, "rate", 0.0,
            "Sim-time speed factor (the data has a 60 s cadence); 0 = as fast as possible.",
            type=ParameterType.PARAMETER_DOUBLE,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=MAX_RATE)],
        )
        topics = declare_read_only(
            self, "topics", Parameter.Type.STRING_ARRAY,
            "Topics to play; unset = all topics of the bag.",
        )
        loop = declare_read_only(
            self, "loop", False, "Start again at the end of the bag instead of finishing.",
            type=ParameterType.PARAMETER_BOOL,
        )
        publish_clock = declare_read_only(
            self, "publish_clock", True,
            "Publish /clock from the bag timestamps (a recorded /clock is then not republished).",
            type=ParameterType.PARAMETER_BOOL,
        )
        wait_for = declare_read_only(
            self, "wait_for_subscribers", 1,
            "Before playing, wait until every played topic has this many subscriptions.",
            type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=1000, step=1)],
        )
        max_in_flight = declare_read_only(
            self, "max_in_flight", DEFAULT_MAX_IN_FLIGHT,
            f"At most this many epochs unanswered on {DEFAULT_ACK_TOPIC}; 0 = as fast as possible.",
            type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=1_000_000, step=1)],
        )
        try:
            self.player = BagPlayer(
                self, bag, rate=rate, topics=[name for name in topics or () if name], loop=loop,
                publish_clock=publish_clock, wait_for_subscribers=wait_for, max_in_flight=max_in_flight,
            )
        except BagError:
            super().destroy_node()
            raise

    @property
    def finished(self) -> bool:
        """Whether the player played the whole bag."""
        return self.player is not None and self.player.finished

    def destroy_node(self) -> None:
        """Stop the player, then destroy the node."""
        if self.player is not None:
            self.player.close()
        super().destroy_node()


HELP = f"""usage: bag_player [--ros-args -p NAME:=VALUE ...]

Republish a rosbag2 directory (MCAP storage) and /clock; exits at the end unless loop.

parameters:
  bag                   bag directory, default {DEFAULT_BAG!r}
  rate                  sim-time speed factor, 0 = as fast as possible (default 0.0)
  topics                topics to play, default all
  loop                  start again at the end, default false
  publish_clock         publish /clock from the bag timestamps, default true
  wait_for_subscribers  subscriptions per topic to wait for before playing, default 1
  max_in_flight         epochs unanswered by the estimator, 0 = as fast as possible (default {DEFAULT_MAX_IN_FLIGHT})

exit status: 0 at the end of the bag; 2 when the bag cannot be played (missing, damaged).
"""


def main(args: list[str] | None = None) -> int:
    """Run ``bag_player`` until the bag is played (or SIGINT/SIGTERM); returns the exit code."""
    return run_node(
        NODE_NAME, BagPlayerNode, args, until=lambda node: node.finished, errors=(BagError,),
        error_status=2, fatal=False, own_signals=True, help_text=HELP,
    )


if __name__ == "__main__":
    sys.exit(main())

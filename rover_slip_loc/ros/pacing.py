"""Pacing of the publishers that feed the estimator (``simulator``, ``bag_player``).

A sender publishes an epoch only while fewer than ``max_in_flight`` of its epochs are
unanswered: :class:`InFlightWindow` counts the estimator's outputs on ``ack_topic``
(``odometry/slip_corrected``, one per measurement used) as the answers. So a burst never
outruns the estimator, in one process or across processes, whatever the input QoS; and the
sender is as fast as the estimator. An epoch the estimator rejects is never answered: after
``ack_timeout_s`` without an answer the window is forgiven (the sender goes on; the
estimator counts the rejection). Where nothing publishes on ``ack_topic`` (no estimator, e.g.
only a recorder) the window is open. ``max_in_flight = 0``: as fast as possible (no window).
"""
from __future__ import annotations

import time

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_ACK_TOPIC = "odometry/slip_corrected"
DEFAULT_MAX_IN_FLIGHT = 10
DEFAULT_ACK_TIMEOUT_S = 2.0
ACK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class InFlightWindow:
    """At most ``max_in_flight`` epochs published and not yet answered on ``ack_topic``."""

    def __init__(self, node: Node, max_in_flight: int = DEFAULT_MAX_IN_FLIGHT, ack_topic: str = DEFAULT_ACK_TOPIC,
                 ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S) -> None:
        self.max_in_flight = int(max_in_flight)
        self.ack_timeout_s = float(ack_timeout_s)
        self.published = 0
        self.answered = 0
        self.forgiven = 0  # epochs given up on after the timeout (rejected by the estimator?)
        self._since = time.monotonic()
        self._subscription = (
            node.create_subscription(Odometry, ack_topic, self._on_answer, ACK_QOS) if self.max_in_flight > 0 else None
        )

    def _on_answer(self, _msg: Odometry) -> None:
        self.answered += 1
        self._since = time.monotonic()

    @property
    def in_flight(self) -> int:
        return max(0, self.published - self.answered - self.forgiven)

    def note_published(self) -> None:
        """One more epoch is out."""
        if self.in_flight == 0:
            self._since = time.monotonic()
        self.published += 1

    def open(self) -> bool:
        """Whether the next epoch may go out now."""
        if self._subscription is None or self._subscription.get_publisher_count() == 0:
            return True
        if self.in_flight < self.max_in_flight:
            return True
        if time.monotonic() - self._since > self.ack_timeout_s:
            self.forgiven += self.in_flight
            self._since = time.monotonic()
            return True
        return False

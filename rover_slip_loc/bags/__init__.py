"""rosbag2 bags in MCAP storage without rosbag2_py: QoS and metadata conventions, writer, reader, recovery."""
from __future__ import annotations

from rover_slip_loc.bags.qos import absolute_topic, jazzy_typestore, parse_qos_profiles, qos_profiles_as_dicts
from rover_slip_loc.bags.reader import TopicInfo, message_counts, read_messages, read_raw_messages, select_topics, topic_infos
from rover_slip_loc.bags.recover import recover
from rover_slip_loc.bags.reader import is_complete
from rover_slip_loc.bags.writer import BagWriter

__all__ = [
    "BagWriter",
    "TopicInfo",
    "absolute_topic",
    "is_complete",
    "jazzy_typestore",
    "message_counts",
    "parse_qos_profiles",
    "qos_profiles_as_dicts",
    "read_messages",
    "read_raw_messages",
    "recover",
    "select_topics",
    "topic_infos",
]

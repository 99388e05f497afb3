"""rosbag2 conventions shared by writer and reader: metadata constants, the Jazzy type store,
topic names and offered-QoS profiles (metadata version 9 form)."""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from functools import lru_cache
from typing import Any

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from rover_slip_loc.errors import BagError

METADATA_VERSION = 9
"""rosbag2 metadata version written (the one of ROS 2 Jazzy's rosbag2)."""
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE = "metadata.yaml"
DEFAULT_CHUNK_INTERVAL_NS = 1_000_000_000
"""Bag-time span after which the pending chunk is written out (see the module docstring)."""

QosProfiles = str | Sequence[Mapping[str, Any]]
"""Offered QoS profiles as rosbag2 stores them: a YAML string (metadata <= 8) or a list of
dictionaries (metadata 9) with the keys of :data:`QOS_KEYS`."""

QOS_KEYS = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)
_QOS_ENUMS: dict[str, type[QosHistory | QosReliability | QosDurability | QosLiveliness]] = {
    "history": QosHistory,
    "reliability": QosReliability,
    "durability": QosDurability,
    "liveliness": QosLiveliness,
}
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The rosbags type store of ROS 2 Jazzy (message definitions and type hashes)."""
    return get_typestore(Stores.ROS2_JAZZY)


def absolute_topic(name: str) -> str:
    """``name`` with a leading slash, as rosbag2 stores topic names."""
    if not isinstance(name, str) or not name.strip("/"):
        raise BagError(f"invalid topic name {name!r}")
    return name if name.startswith("/") else f"/{name}"




def _enum_value(key: str, value: Any) -> Any:
    enum = _QOS_ENUMS[key]
    try:
        if isinstance(value, bool):
            raise KeyError(value)
        if isinstance(value, int):
            return enum(value)
        return enum.__members__[str(value).upper()]
    except (KeyError, ValueError):
        allowed = ", ".join(name.lower() for name in enum.__members__)
        raise BagError(f"QoS {key} {value!r} is not one of: {allowed}") from None


def _duration_value(key: str, value: Any) -> QosTime:
    if not isinstance(value, Mapping):
        raise BagError(f"QoS {key} must be a mapping with sec and nsec, not {value!r}")
    sec, nsec = value.get("sec", 0), value.get("nsec", 0)
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (sec, nsec)):
        raise BagError(f"QoS {key} must have non-negative integer sec and nsec, not {value!r}")
    return QosTime(sec, nsec)


def parse_qos_profiles(profiles: QosProfiles | None) -> list[Qos]:
    """Offered QoS profiles in rosbag2 metadata form -> rosbags :class:`Qos` tuples.

    Accepts the YAML string of metadata version <= 8 or the list of dictionaries of version 9,
    with enum values given as names (``reliable``, ``keep_last``, ...) or as the rmw integers.
    Missing keys take rmw's ``system_default`` / zero values.
    """
    if profiles is None:
        return []
    if isinstance(profiles, str):
        if not profiles.strip():
            return []
        try:
            loaded = yaml.safe_load(profiles)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles is not valid YAML: {exc}") from None
        profiles = loaded if loaded is not None else []
    if not isinstance(profiles, Sequence) or isinstance(profiles, str | bytes):
        raise BagError(f"offered_qos_profiles must be a list of mappings, not {profiles!r}")
    parsed = []
    for profile in profiles:
        if not isinstance(profile, Mapping):
            raise BagError(f"an offered QoS profile must be a mapping, not {profile!r}")
        unknown = set(profile) - set(QOS_KEYS)
        if unknown:
            raise BagError(f"unknown QoS keys {sorted(unknown)}; allowed: {', '.join(QOS_KEYS)}")
        depth = profile.get("depth", 0)
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
            raise BagError(f"QoS depth must be a non-negative integer, not {depth!r}")
        avoid = profile.get("avoid_ros_namespace_conventions", False)
        if not isinstance(avoid, bool):
            raise BagError(f"QoS avoid_ros_namespace_conventions must be a bool, not {avoid!r}")
        enums = {key: _enum_value(key, profile.get(key, 0)) for key in _QOS_ENUMS}
        times = {key: _duration_value(key, profile.get(key, {})) for key in _QOS_DURATIONS}
        parsed.append(Qos(depth=depth, avoid_ros_namespace_conventions=avoid, **enums, **times))
    return parsed


def qos_profiles_as_dicts(profiles: Iterable[Qos]) -> list[dict[str, Any]]:
    """rosbags :class:`Qos` tuples -> the list of dictionaries of metadata version 9."""
    return [{key: _qos_value(qos, key) for key in QOS_KEYS} for qos in profiles]


def _qos_value(qos: Qos, key: str) -> Any:
    value = getattr(qos, key)
    if key in _QOS_ENUMS:
        return value.name.lower()
    if key in _QOS_DURATIONS:
        return {"sec": value.sec, "nsec": value.nsec}
    return value



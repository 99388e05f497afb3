"""The ``slip_estimator`` node run offline on a bag: its parameters from a params file and its input
handling (:class:`~rover_slip_loc.estimation.measurement_stream.MeasurementStream`) fed in bag order."""
from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping
from typing import Any


from rover_slip_loc.bags import read_messages, topic_infos
from rover_slip_loc.physics.config import Rover, Soil, load_rover, load_soil
from rover_slip_loc.errors import ConfigError, EvaluationError
from rover_slip_loc.estimation.estimators import Estimate
from rover_slip_loc.estimation import measurement_stream as stream
from rover_slip_loc.estimation.measurement_stream import MeasurementStream, stream_options
from rover_slip_loc.estimation.parameters import ParameterWarning, load_parameters, soil_from_parameters
from rover_slip_loc.resources import config_path


# -- topics (bag names are absolute; the node's are relative to its namespace) ----------------

GROUND_TRUTH_TOPIC = "/ground_truth/odom"
JOINT_TOPIC = "/" + stream.JOINT_TOPIC  # as recorded: absolute names
IMU_TOPIC = "/" + stream.IMU_TOPIC
SLIP_ODOM_TOPIC = stream.SLIP_ODOM_TOPIC
DR_ODOM_TOPIC = stream.DR_ODOM_TOPIC
NODE_OUTPUT_TOPICS = (SLIP_ODOM_TOPIC, DR_ODOM_TOPIC)
"""Keys of :func:`rerun`'s result: the node's output topic names."""
RERUN_PREFIX = "rerun/"
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"


# -- node parameters -------------------------------------------------------------------------


def node_parameters(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The ``slip_estimator`` parameters, complete and checked as the node checks them
    (:func:`~rover_slip_loc.estimation.parameters.validate`): the node's params file ``path``
    (default ``config/slip_estimator.yaml`` if it exists, else the schema's defaults).

    The file is a ROS 2 params file: ``slip_estimator`` (or ``/slip_estimator``, ``/**``) ->
    ``ros__parameters`` -> values. Raises ConfigError (``path: key = value: allowed is ...``)
    for a bad value; warns (:class:`ParameterWarning`) for each unknown key."""
    if path is None:
        try:
            candidate = config_path("slip_estimator.yaml")
        except ConfigError:
            candidate = None
        path = candidate if candidate is not None and candidate.is_file() else None
    try:
        params, unknown = load_parameters(path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    for text in unknown:
        warnings.warn(f"{path}: {text}", ParameterWarning, stacklevel=2)
    return params


# -- the node's input handling, without middleware --------------------------------------------


class OfflineSlipEstimator:
    """The ``slip_estimator`` node's input handling without ROS: feed it the bag's
    ``joint_states`` and ``imu/data`` messages in bag order (:meth:`receive`); the estimates
    the node would publish collect in :attr:`outputs` (keyed by the node's topics), rejected
    inputs in :attr:`rejected` (the node's reasons, those that occurred)."""

    def __init__(
        self,
        rover: Rover,
        soil: Soil,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        **stream_options: Any,
    ) -> None:
        """``stream_options``: the keyword arguments of
        :class:`~rover_slip_loc.estimation.measurement_stream.MeasurementStream` (default: the node's;
        :func:`~rover_slip_loc.estimation.measurement_stream.stream_options` gives them from its parameters)."""
        self.stream = MeasurementStream(rover, soil, initial_pose, **stream_options)
        self.soil = self.stream.soil
        self.initial_pose = self.stream.initial_pose
        self.outputs: dict[str, list[Estimate]] = {t: [] for t in NODE_OUTPUT_TOPICS}
        self._add = {JOINT_TOPIC: self.stream.add_joint_state, IMU_TOPIC: self.stream.add_imu}

    @property
    def rejected(self) -> dict[str, int]:
        """Reason -> count of the rejections that occurred."""
        return {reason: n for reason, n in self.stream.rejected.items() if n}

    @property
    def resets(self) -> int:
        """How many times the estimators were reset."""
        return self.stream.counts["resets"]

    def receive(self, topic: str, msg: Any) -> None:
        """One ``/joint_states`` or ``/imu/data`` message (other topics are ignored)."""
        add = self._add.get(topic)
        if add is None:
            return
        for slip, dr in add(msg).outputs:
            self.outputs[SLIP_ODOM_TOPIC].append(slip)
            self.outputs[DR_ODOM_TOPIC].append(dr)


def offline_estimator(
    bag_path: str | os.PathLike[str],
    topics: Iterable[str],
    soil: Soil | str | None,
    soil_error: float | None,
    initial_pose: tuple[float, float, float],
    params: Mapping[str, Any],
) -> OfflineSlipEstimator:
    """Run the bag (whose topics are ``topics``) through an :class:`OfflineSlipEstimator` set
    up from the node's parameters ``params`` (:func:`node_parameters`) and the overrides."""
    p = dict(params)
    if soil is None:
        if soil_error is not None:
            p["soil_error"] = soil_error
        assumed = soil_from_parameters(p)
    else:
        assumed = load_soil(soil) if isinstance(soil, str) else soil
        if soil_error:
            assumed = assumed.scaled(float(soil_error))
    est = OfflineSlipEstimator(load_rover(), assumed, initial_pose, **stream_options(p))
    present = set(topics)
    missing = [t for t in (JOINT_TOPIC, IMU_TOPIC) if t not in present]
    if missing:
        raise EvaluationError(f"bag {bag_path} has no {' and no '.join(missing)} topic: nothing to rerun")
    for topic, _, msg in read_messages(bag_path, [JOINT_TOPIC, IMU_TOPIC]):
        est.receive(topic, msg)
    return est


def rerun(
    bag_path: str | os.PathLike[str],
    *,
    soil: Soil | str | None = None,
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    soil_error: float | None = None,
    params: str | os.PathLike[str] | None = None,
) -> dict[str, list[Estimate]]:
    """The estimates the ``slip_estimator`` node publishes for the bag's ``joint_states`` and
    ``imu/data``, computed offline in bag order: ``{"odometry/slip_corrected": [...],
    "odometry/wheel_imu": [...]}`` (one :class:`Estimate` per published message).

    Args:
        soil: the assumed soil (a :class:`Soil` or a name of ``config/soils.yaml``); ``None``:
            the node's params (``params`` file, default ``config/slip_estimator.yaml``, else
            the node's defaults), including their ``soil_error``.
        initial_pose: (x [m], y [m], heading [rad]), as the node's ``initial_*`` parameters.
        soil_error: mis-models the soil (:meth:`Soil.scaled`); ``None``: the params' value
            when ``soil`` is ``None``, else 0.
        params: the node's params file (for the soil and the stream's options:
            :data:`~rover_slip_loc.estimation.measurement_stream.STREAM_PARAMETERS`), checked as the node checks it.
    """
    p = node_parameters(params)
    est = offline_estimator(bag_path, topic_infos(bag_path), soil, soil_error, initial_pose, p)
    return {topic: list(estimates) for topic, estimates in est.outputs.items()}



"""Shared test fixtures: DDS isolation and an rclpy context per test.

At import (before any test imports rclpy) the DDS traffic of this pytest process is confined:

* ``ROS_DOMAIN_ID`` is set to a domain derived from the process id (1..100), so that
  concurrent test runs on the same machine do not see each other's topics;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so nothing leaves the machine;
* SIGINT is Python's default, also where pytest was started with it ignored (a background job),
  so that the nodes a test starts take a Ctrl-C as from a terminal.

Subprocesses started by tests inherit both. Node tests use the ``ros_context`` fixture (an
initialised :class:`rclpy.context.Context` of their own, shut down afterwards) and
``spin_until`` (bounded spinning until a condition holds).
"""
from __future__ import annotations

import importlib.util
import os
import signal
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

TEST_DOMAIN_ID = 1 + os.getpid() % 100
os.environ["ROS_DOMAIN_ID"] = str(TEST_DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; would override the range
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # Started as a shell's background job (`.ci/run &`, nohup), which ignores SIGINT: every node a
    # test starts would inherit that and, as a POSIX program should, keep ignoring it until its
    # own handlers are up, so a test's Ctrl-C at start-up would be lost and the node left running.
    # The tests send SIGINT as a terminal's Ctrl-C does: from Python's default disposition.
    signal.signal(signal.SIGINT, signal.default_int_handler)

SPIN_TIMEOUT_S = 5.0
"""Default bound of :func:`spin_until`: generous for a loaded 2-core machine."""


# Import name -> the requirements.txt line that provides it. A missing one fails the whole run
# at its start (no test is skipped for it): `bash tools/setup.sh` installs them all.
REQUIRED_MODULES = {
    "rclpy": "ros-jazzy-rclpy",
    "sensor_msgs": "ros-jazzy-common-interfaces",
    "nav_msgs": "ros-jazzy-common-interfaces",
    "numpy": "numpy",
    "scipy": "scipy",
    "numba": "numba",
    "yaml": "PyYAML",
    "mcap": "mcap",
    "mcap_ros2": "mcap-ros2-support",
    "rosbags": "rosbags",
    "matplotlib": "matplotlib",
    "PIL": "pillow",
    "tqdm": "tqdm",
}


def missing_requirements() -> dict[str, str]:
    """The entries of REQUIRED_MODULES that this Python cannot import."""
    missing = {}
    for name, package in REQUIRED_MODULES.items():
        try:
            found = importlib.util.find_spec(name) is not None
        except ImportError:  # e.g. a parent package that fails to import
            found = False
        if not found:
            missing[name] = package
    return missing


def pytest_sessionstart(session: pytest.Session) -> None:
    """Fail, naming what to install, instead of letting node or bag tests skip or error one by one."""
    missing = missing_requirements()
    if missing:
        wanted = ", ".join(sorted(set(missing.values())))
        raise pytest.UsageError(
            f"the test suite needs {wanted} (cannot import {', '.join(sorted(missing))}): "
            "run `bash tools/setup.sh`, or `pip install -r requirements.txt` in this Python"
        )


def pytest_configure(config: pytest.Config) -> None:
    """Silence a warning of the environment, not of this package: the PyPI rclpy wheels load
    rosidl_parser -> lark on the first node, and lark imports the deprecated ``sre_*``."""
    config.addinivalue_line(
        "filterwarnings", "ignore:module 'sre_(parse|constants)' is deprecated:DeprecationWarning"
    )


@pytest.fixture(scope="session", autouse=True)
def dds_isolation() -> Iterator[int]:
    """The ROS domain of this test session (the environment is set at conftest import)."""
    assert os.environ["ROS_DOMAIN_ID"] == str(TEST_DOMAIN_ID)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    yield TEST_DOMAIN_ID


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """An initialised rclpy Context of the test's own (no signal handlers), shut down after.

    Create nodes with ``rclpy.create_node(name, context=ros_context)`` (or ``Node(...,
    context=ros_context)``) and executors with ``SingleThreadedExecutor(context=ros_context)``;
    destroy the nodes in the test (or let the context shutdown do it).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(context=context, domain_id=TEST_DOMAIN_ID,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def _spin_until(
    executor: Any,
    condition: Callable[[], bool],
    timeout_s: float = SPIN_TIMEOUT_S,
    *,
    what: str = "condition",
) -> float:
    """Spin ``executor`` until ``condition()`` holds; fail the test after ``timeout_s``.

    Returns the time it took. Each ``spin_once`` waits at most 50 ms.
    """
    start = time.monotonic()
    deadline = start + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)
    return time.monotonic() - start


@pytest.fixture
def spin_until() -> Callable[..., float]:
    """``spin_until(executor, condition, timeout_s=5.0, what='...')``: bounded spinning."""
    return _spin_until

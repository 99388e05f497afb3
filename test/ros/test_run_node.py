"""``run_node``'s spin loop on rclpy's EventsExecutor: an exception out of a callback is raised
out of the loop as SingleThreadedExecutor raised it out of ``spin_once`` (one line for the
node's own errors, no executor log), also for entities created while spinning; stop requests."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.subscription import Subscription
from std_msgs.msg import String

from rover_slip_loc.errors import BagError
from rover_slip_loc.ros.run import SPIN_TIMEOUT_S, CallbackErrors

REPO = Path(__file__).resolve().parents[2]

TOY = textwrap.dedent(
    """
    import sys, time
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from std_msgs.msg import String
    from rover_slip_loc.errors import BagError
    from rover_slip_loc.ros.run import run_node

    MODE = sys.argv[1]

    class Toy(Node):
        # Publishes to itself every 20 ms; subscribes only once spinning (as the recorder does).
        def __init__(self):
            super().__init__("toy")
            self.sent = 0
            self.pub = self.create_publisher(String, "toy_echo", 10)
            self.create_timer(0.02, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

        def _tick(self):
            self.sent += 1
            if self.sent == 3:
                self.create_subscription(String, "toy_echo", self._on_echo, 10)
                self.get_logger().info("subscribed")
            self.pub.publish(String(data=str(self.sent)))

        def _on_echo(self, msg):
            if MODE == "error" and int(msg.data) >= 10:
                raise BagError(f"cannot write message {msg.data}")
            if MODE == "bug" and int(msg.data) >= 10:
                raise ZeroDivisionError(f"a bug at message {msg.data}")

    status = run_node("toy", Toy, ["toy"], errors=(BagError,), error_status=1, fatal=False,
                      own_signals=True)
    print(f"status {status}", file=sys.stderr)
    sys.exit(status)
    """
)


def _toy(mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", TOY, mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def test_callback_errors_keeps_the_exception_and_skips_later_callbacks(ros_context):
    node = Node("guarded", context=ros_context)
    seen: list[object] = []

    def on_message(msg):
        seen.append(msg)
        raise BagError("disk full")

    sub = node.create_subscription(String, "guarded_a", on_message, 10)
    with_info = node.create_subscription(String, "guarded_b", lambda msg, info: seen.append(info), 10)
    timer = node.create_timer(10.0, lambda: seen.append("tick"))
    errors = CallbackErrors()
    errors.guard(node)
    errors.guard(node)  # wraps once
    assert sub.callback.__wrapped__ is on_message
    # rclpy tells the callback kinds by their signature: the wrapping keeps it
    assert sub._callback_type is Subscription.CallbackType.MessageOnly
    assert with_info._callback_type is Subscription.CallbackType.WithMessageInfo
    errors.raise_error()  # nothing kept yet
    timer.callback()
    assert seen == ["tick"]
    assert sub.callback(String(data="x")) is None  # kept, not raised
    timer.callback()  # after an error: not called
    assert len(seen) == 2
    with pytest.raises(BagError, match="disk full"):
        errors.raise_error()
    later = node.create_subscription(String, "guarded_c", lambda msg: None, 10)
    errors.guard(node)
    assert later.callback._guarded
    node.destroy_node()


@pytest.mark.parametrize("mode", ["error", "bug"])
def test_an_exception_in_a_callback_of_a_subscription_made_while_spinning_ends_run_node(mode):
    """The node's own error: one ERROR line, exit code ``error_status``; another exception:
    its traceback, exit 1. Neither with the EventsExecutor's FATAL "Exception in ..." line."""
    process = _toy(mode)
    _, err = process.communicate(timeout=60)
    assert not [line for line in err.splitlines() if "FATAL" in line or "WARN" in line], err
    if mode == "error":
        assert process.returncode == 1 and "Traceback" not in err, err
        (line,) = [line for line in err.splitlines() if "ERROR" in line]
        assert line.endswith("[toy]: cannot write message 10"), line
    else:
        assert process.returncode == 1 and "Traceback" in err, err
        assert err.rstrip().splitlines()[-1] == "ZeroDivisionError: a bug at message 10", err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_request_ends_the_spin_within_the_spin_timeout(signum):
    process = _toy("idle")
    deadline = time.monotonic() + 60
    seen = []
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        seen.append(line)
        if "subscribed" in line or not line:
            break
    assert any("subscribed" in line for line in seen), "".join(seen)
    sent = time.monotonic()
    process.send_signal(signum)
    _, err = process.communicate(timeout=30)
    took = time.monotonic() - sent
    assert process.returncode == 0 and "status 0" in err, "".join(seen) + err
    assert "Traceback" not in err and "Error" not in err, err
    assert took < 30 * SPIN_TIMEOUT_S  # noticed within SPIN_TIMEOUT_S; the rest is the process ending

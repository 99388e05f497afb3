"""What the nodes share: their ``main()`` (init, construct, spin, shut down, exit code),
read-only parameter declaration, and the parameter values of a command line."""
from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from rover_slip_loc.estimation.parameters import read_params_file


def declare_read_only(node: Node, name: str, default: Any, description: str, **descriptor: Any) -> Any:
    """Declare a read-only parameter of ``node`` and return its value; ``descriptor`` holds
    further :class:`ParameterDescriptor` fields (``type``, ranges)."""
    return node.declare_parameter(
        name, default, ParameterDescriptor(description=description, read_only=True, **descriptor)
    ).value



def _ros_arg_sections(args: Sequence[str]) -> list[list[str]]:
    """The ``--ros-args ... [--]`` sections of a command line."""
    sections, current = [], None
    for arg in args:
        if arg == "--ros-args":
            current = []
            sections.append(current)
        elif arg == "--" and current is not None:
            current = None
        elif current is not None:
            current.append(arg)
    return sections


def parameter_values_from_args(args: Sequence[str], node_name: str) -> dict[str, Any]:
    """The parameter values a command line gives the node ``node_name`` (its params files'
    sections, then ``-p NAME:=VALUE``, in order, as rclpy applies them), so that they can be
    validated before the node starts. ``-r __node:=NEW`` renames the node."""
    sections = _ros_arg_sections(args)
    for tokens in sections:
        for flag, value in zip(tokens, tokens[1:]):
            if flag in ("-r", "--remap") and value.startswith("__node:="):
                node_name = value.split(":=", 1)[1]
    values: dict[str, Any] = {}
    for tokens in sections:
        for flag, value in zip(tokens, tokens[1:]):
            if flag == "--params-file":
                values.update(read_params_file(value, node_name, strict=False))
            elif flag in ("-p", "--param") and ":=" in value:
                name, _, text = value.partition(":=")
                if ":" in name:  # node:name:=value
                    target, _, name = name.rpartition(":")
                    if target.rsplit("/", 1)[-1] != node_name.rsplit("/", 1)[-1]:
                        continue
                values[name] = yaml.safe_load(text) if text else ""
    return values

def run_node(
    name: str,
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    until: Callable[[Node], bool] | None = None,
    errors: tuple[type[BaseException], ...] = (),
    error_status: int = 2,
    fatal: bool = True,
    own_signals: bool = False,
    help_text: str | None = None,
) -> int:
    """Init rclpy with ``args``, build the node with ``factory()`` and spin it until shutdown
    (SIGINT, ``ExternalShutdownException``) or ``until(node)``; then destroy the node and shut
    rclpy down. Returns 0, or ``error_status`` after one of ``errors`` (logged under ``name``,
    as fatal or, ``fatal=False``, as an error).

    ``own_signals``: rclpy installs no signal handlers; SIGINT and SIGTERM end the spin instead
    (the previous handlers are restored at the end), so that the node's ``destroy_node`` runs
    on both.

    ``help_text``: printed instead (exit code 0) when the non-ROS arguments hold ``-h`` or
    ``--help``."""
    if help_text is not None:
        args = sys.argv if args is None else args
        if {"-h", "--help"} & set(remove_ros_args(args)[1:]):
            print(help_text, end="")
            return 0
    stop = threading.Event()
    previous = {}
    if own_signals:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    else:
        rclpy.init(args=args)
    node: Node | None = None
    status = 0
    try:
        node = factory()
        if until is None and not own_signals:
            rclpy.spin(node)
        else:
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while not stop.is_set() and rclpy.ok() and not (until is not None and until(node)):
                executor.spin_once(timeout_sec=0.1)
    except errors as exc:
        logger = rclpy.logging.get_logger(name)
        (logger.fatal if fatal else logger.error)(str(exc))
        status = error_status
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status

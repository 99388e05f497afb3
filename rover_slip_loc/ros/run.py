"""What the nodes share: their ``main()`` (help, argument checks, init, construct, spin, shut
down, exit code), read-only parameter declaration, and the parameter values of a command line.

A node's command line is checked before rclpy sees it, so that every way to get it wrong is
one line naming the argument or file, what was wrong and what is allowed, and exit code 2 --
never a traceback: a params file that is missing, unreadable, binary, not YAML (syntax, tabs),
not a mapping or without ``ros__parameters``; ``-p`` without ``:=``, name or value; a flag at
the end of ``--ros-args`` without its value (:func:`parameter_values_from_args`, with the
parsing of :mod:`rover_slip_loc.estimation.parameters`). What rclpy still refuses (its own
argument parser in ``rclpy.init``, a node name, a parameter type at declaration) is caught and
reported the same way (:data:`ARGUMENT_ERRORS`). ``--help`` is looked for without rclpy's
parser, so it prints the help (exit 0) whatever else the command line holds.
"""
from __future__ import annotations

import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from rover_slip_loc.errors import ConfigError
from rover_slip_loc.estimation.parameters import parse_parameter_rule, read_params_file

ARGUMENT_STATUS = 2
"""Exit code of a node whose command line or parameters are wrong."""

ARGUMENT_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError, ParameterException, NameValidationException, _rclpy.RCLError, _rclpy.UnknownROSArgsError,
)
"""What a wrong command line raises: our checks' ConfigError, and what rclpy raises for one
(its argument parser, a node or namespace name, a parameter's type or value)."""

ROS_FLAGS_WITH_VALUE = frozenset({
    "-p", "--param", "-r", "--remap", "--params-file", "-e", "--enclave",
    "--log-level", "--log-config-file", "--log-file-name",
})
"""The ``--ros-args`` flags followed by a value (rcl's, Jazzy)."""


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


def non_ros_args(args: Sequence[str]) -> list[str]:
    """``args`` without its ``--ros-args ... [--]`` sections (as rclpy's ``remove_ros_args``,
    but without rclpy's parser, which raises on a malformed section)."""
    kept, inside = [], False
    for arg in args:
        if arg == "--ros-args":
            inside = True
        elif arg == "--" and inside:
            inside = False
        elif not inside:
            kept.append(arg)
    return kept


def ros_arg_items(args: Sequence[str]) -> list[tuple[str, str]]:
    """The ``(flag, value)`` pairs of a command line's ``--ros-args`` sections (``value`` empty
    for a flag without one). ConfigError for a flag of :data:`ROS_FLAGS_WITH_VALUE` at the end
    of its section."""
    items = []
    for tokens in _ros_arg_sections(args):
        rest = iter(tokens)
        for flag in rest:
            if flag in ROS_FLAGS_WITH_VALUE:
                value = next(rest, None)
                if value is None:
                    hint = "NAME:=VALUE" if flag in ("-p", "--param") else "FILE" if "file" in flag else "VALUE"
                    raise ConfigError(f"--ros-args ... {flag}: no value after {flag}; allowed is {flag} {hint}")
                items.append((flag, value))
            else:
                items.append((flag, ""))
    return items


def parameter_values_from_args(args: Sequence[str], node_name: str) -> dict[str, Any]:
    """The parameter values a command line gives the node ``node_name`` (its params files'
    sections, then ``-p NAME:=VALUE``, in order, as rclpy applies them), so that they can be
    validated before the node starts. ``-r __node:=NEW`` renames the node.

    Every params file and ``-p`` is checked, also those for other nodes (rcl parses them all):
    ConfigError, one line naming the file or argument, for a malformed one."""
    items = ros_arg_items(args)
    for flag, value in items:
        if flag in ("-r", "--remap") and value.startswith("__node:="):
            node_name = value.split(":=", 1)[1]
    base = node_name.rsplit("/", 1)[-1]
    values: dict[str, Any] = {}
    for flag, value in items:
        if flag == "--params-file":
            values.update(read_params_file(value, node_name, strict=False))
        elif flag in ("-p", "--param"):
            target, name, parsed = parse_parameter_rule(value)
            if not target or target.rsplit("/", 1)[-1] == base:
                values[name] = parsed
    return values


def wants_help(args: Sequence[str]) -> bool:
    """Whether the non-ROS arguments (after the program name) ask for ``-h``/``--help``."""
    return bool({"-h", "--help"} & set(non_ros_args(args)[1:]))


def one_line(exc: BaseException) -> str:
    """A command-line error's message in one line; rcl's (``_rclpy`` exceptions) without the
    C source locations it appends (``, at /project/src/parse.c:782``)."""
    text = str(exc)
    if isinstance(exc, _rclpy.UnknownROSArgsError):  # its message is the list of them
        text = (f"unknown ROS arguments {text}; allowed are rcl's --ros-args flags "
                "(-p NAME:=VALUE, -r FROM:=TO, --params-file FILE, --log-level LEVEL, ...)")
    elif isinstance(exc, _rclpy.RCLError):
        text = re.sub(r",? at /\S+:\d+", "", text)
    return " ".join(text.split()) or type(exc).__name__


def _report(name: str, text: str, fatal: bool = True) -> None:
    """Log ``text`` under the logger ``name`` (works before ``rclpy.init``)."""
    logger = rclpy.logging.get_logger(name)
    (logger.fatal if fatal else logger.error)(text)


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
    """Check the command line, init rclpy with ``args``, build the node with ``factory()`` and
    spin it until shutdown (SIGINT, ``ExternalShutdownException``) or ``until(node)``; then
    destroy the node and shut rclpy down. Returns 0, or ``error_status`` after one of
    ``errors`` (logged under ``name``, as fatal or, ``fatal=False``, as an error), or
    :data:`ARGUMENT_STATUS` (2) after a wrong command line or parameter (one fatal line: see
    the module docstring), found before ``rclpy.init``, by it or while the node is built.

    ``own_signals``: rclpy installs no signal handlers; SIGINT and SIGTERM end the spin instead
    (from before ``rclpy.init``: a stop request while the node is being built ends it as soon
    as it is; the previous handlers are restored at the end; after a stop request, both are
    ignored from then on), so that the node's ``destroy_node`` runs on both and exit code is 0.

    ``help_text``: printed instead (exit code 0) when the non-ROS arguments hold ``-h`` or
    ``--help``, before anything else is looked at."""
    argv = list(sys.argv if args is None else args)
    if help_text is not None and wants_help(argv):
        print(help_text, end="")
        return 0
    try:
        parameter_values_from_args(argv, name)  # the files and -p rules, before rcl's parser
    except ConfigError as exc:
        _report(name, one_line(exc))
        return ARGUMENT_STATUS
    stop = threading.Event()
    previous = {}
    if own_signals:
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node: Node | None = None
    status = 0
    try:
        if own_signals:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        else:
            rclpy.init(args=args)
        node = factory()
        if until is None and not own_signals:
            rclpy.spin(node)
        else:
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while not stop.is_set() and rclpy.ok() and not (until is not None and until(node)):
                executor.spin_once(timeout_sec=0.1)
    except errors as exc:
        _report(name, str(exc), fatal)
        status = error_status
    except ARGUMENT_ERRORS as exc:
        if node is not None:  # raised while spinning: not the command line's, not ours to hide
            raise
        _report(name, one_line(exc))
        status = ARGUMENT_STATUS
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            # After a stop request, a second one is redundant: Ctrl-C under `ros2 launch` sends
            # SIGINT twice (the terminal's, then launch's); restoring Python's handler here
            # would turn the second into a KeyboardInterrupt or a kill while exiting.
            signal.signal(sig, signal.SIG_IGN if stop.is_set() else handler)
    return status

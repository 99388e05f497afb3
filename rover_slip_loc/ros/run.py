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

import functools
import itertools
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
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

SPIN_TIMEOUT_S = 0.1
"""[s] The longest :func:`run_node` waits in one ``spin_once`` before it looks at its stop
request and ``until(node)`` again."""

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


class CallbackErrors:
    """Keeps the first exception a subscription or timer callback of a node raised, for
    :func:`run_node` to raise out of its spin loop, as rclpy's ``SingleThreadedExecutor`` raises
    it out of ``spin_once``.

    rclpy's ``EventsExecutor`` (Jazzy, rclpy 7.1.6) propagates a callback's exception too, but
    logs it first, as a FATAL ``Exception in 'timers' callback: ...`` line and a WARN with its
    traceback: a node's own error (the recorder's full disk) would no longer be the one line
    that ``run_node`` logs. So the callbacks are wrapped (:meth:`guard`): the exception is kept
    and the callback returns. Once one is kept the node's callbacks are no longer called (one
    executor event can hand over several messages of a subscription): ``run_node`` raises it as
    soon as ``spin_once`` returns, which is after that event. Services are not wrapped (their
    return value is the response; rclpy's own parameter services raise nothing)."""

    def __init__(self) -> None:
        self.error: BaseException | None = None

    def guard(self, node: Node) -> None:
        """Wrap the callbacks of ``node``'s subscriptions and timers not wrapped yet: call it
        after every ``spin_once``, a callback may have created some (the recorder subscribes to
        a topic once its publisher appears). About a microsecond for the estimator's entities."""
        for entity in itertools.chain(node.subscriptions, node.timers):
            if not getattr(entity.callback, "_guarded", False):
                entity.callback = self._wrap(entity.callback)

    def _wrap(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(callback)  # with its signature: rclpy tells a (message) from a (message, info) callback by it
        def guarded(*args: Any) -> Any:
            if self.error is not None:
                return None
            try:
                return callback(*args)
            except BaseException as exc:  # noqa: BLE001 - raised again by raise_error(), whatever it is
                self.error = exc
                return None

        guarded._guarded = True  # type: ignore[attr-defined]
        return guarded

    def raise_error(self) -> None:
        """Raise the kept exception, if a callback raised one (it stays kept)."""
        if self.error is not None:
            raise self.error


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
    shut the executor down, destroy the node and shut rclpy down. Returns 0, or ``error_status``
    after one of ``errors`` (logged under ``name``, as fatal or, ``fatal=False``, as an error), or
    :data:`ARGUMENT_STATUS` (2) after a wrong command line or parameter (one fatal line: see
    the module docstring), found before ``rclpy.init``, by it or while the node is built.

    ``own_signals``: rclpy installs no signal handlers; SIGINT and SIGTERM end the spin instead
    (from before ``rclpy.init``: a stop request while the node is being built ends it as soon
    as it is; the previous handlers are restored at the end; after a stop request, both are
    ignored from then on), so that the node's ``destroy_node`` runs on both and exit code is 0.

    ``help_text``: printed instead (exit code 0) when the non-ROS arguments hold ``-h`` or
    ``--help``, before anything else is looked at.

    The executor is rclpy's ``EventsExecutor`` (``rclpy.experimental``, in Jazzy's rclpy since
    7.1.4), ``spin_once`` in a loop that looks at the stop request and ``until(node)`` after
    every callback and at least every :data:`SPIN_TIMEOUT_S` (``spin_once`` itself raises
    ``ExternalShutdownException`` once the context is shut down). The
    middleware's "new message" callbacks feed its queue, so a message costs no wait set:
    ``SingleThreadedExecutor`` rebuilds one from every entity of the node (parameter services
    and QoS event handlers included) on every ``spin_once``; a do-nothing subscriber process
    cost 450-565 us of CPU per message with it, 234 us with this one (BENCHMARKS.md, "The
    node's CPU per hour of input"). What it does differently, and how this copes:
    an exception out of a callback is logged by it before it propagates (:class:`CallbackErrors`
    keeps it and raises it here instead); it supports no guard conditions (none of this
    package's nodes has one: it would raise RuntimeError out of ``spin_once``); it ignores
    callback groups (one thread: nothing to exclude); it keeps callbacks registered on the
    node's entities until it is shut down, so it is shut down before the node is destroyed."""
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
    executor = None
    status = 0
    try:
        if own_signals:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        else:
            rclpy.init(args=args)
        node = factory()
        callback_errors = CallbackErrors()
        callback_errors.guard(node)
        executor = EventsExecutor()
        executor.add_node(node)
        while not stop.is_set() and not (until is not None and until(node)):
            # Returns after one callback or the timeout; raises ExternalShutdownException once
            # rclpy is shut down (it looks at the context each time: no rclpy.ok() here, ~2 us).
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
            callback_errors.raise_error()
            callback_errors.guard(node)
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
        if executor is not None:  # first: it holds callbacks on the node's subscriptions and timers
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            # After a stop request, a second one is redundant: Ctrl-C under `ros2 launch` sends
            # SIGINT twice (the terminal's, then launch's); restoring Python's handler here
            # would turn the second into a KeyboardInterrupt or a kill while exiting.
            signal.signal(sig, signal.SIG_IGN if stop.is_set() else handler)
    return status

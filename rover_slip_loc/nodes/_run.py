"""The ``main()`` of every node: init, construct, spin, shut down, exit code."""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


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
) -> int:
    """Init rclpy with ``args``, build the node with ``factory()`` and spin it until shutdown
    (SIGINT, ``ExternalShutdownException``) or ``until(node)``; then destroy the node and shut
    rclpy down. Returns 0, or ``error_status`` after one of ``errors`` (logged under ``name``,
    as fatal or, ``fatal=False``, as an error).

    ``own_signals``: rclpy installs no signal handlers; SIGINT and SIGTERM end the spin instead
    (the previous handlers are restored at the end), so that the node's ``destroy_node`` runs
    on both."""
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

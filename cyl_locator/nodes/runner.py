"""Entry-point helper: init, spin a multi-threaded executor, shut down cleanly (Ctrl-C, SIGTERM).

Signals only set a flag that the spin loop checks every 0.1 s: rclpy's own handlers can miss a signal
that arrives while the node starts, leaving a process that ignores SIGTERM.
"""

import gc
import os
import re
import signal
import sys
import threading
import time
import warnings
import weakref
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import (
    ConditionReachedException,
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
    TimeoutException,
)
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from cyl_locator.calibration import CalibrationError
from cyl_locator.heap import keep_freed_memory
from cyl_locator.nodes.parameters import ParameterError
from cyl_locator.parameter_spec import Param, value_text
from cyl_locator.paths import config_file

RCLError = rclpy_implementation.RCLError
STARTUP_ERRORS = (CalibrationError, ParameterError, OSError, ValueError)
QUEUED_WAIT_S = 0.0005  # the spin loop's pause while a submitted callback waits for a thread


class PoolExecutor(MultiThreadedExecutor):
    """rclpy's MultiThreadedExecutor without its busy loop.

    rclpy yields a task it has submitted to its thread pool again on every pass until a thread starts it,
    and submits it again: while the pool's threads wait for the GIL (a pipeline running beside them) the
    spin loop ran 4000-5000 passes a second on it and took half a core from the pipeline. Here a task is
    submitted once, and a pass that finds it still queued pauses briefly instead.
    """

    def __init__(self, num_threads: int) -> None:
        super().__init__(num_threads=num_threads)
        self._submitted: weakref.WeakSet = weakref.WeakSet()

    def _spin_once_impl(self, timeout_sec: float | None = None,
                        wait_condition: Callable[[], bool] = lambda: False) -> None:
        try:
            handler, _, _ = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException, ConditionReachedException):
            return
        if handler in self._submitted:  # queued, not started yet: let a pool thread take the GIL
            time.sleep(QUEUED_WAIT_S)
            return
        self._submitted.add(handler)
        self._executor.submit(handler)
        self._futures.append(handler)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()  # raise any exceptions


def usage(executable: str, doc: str, table: Sequence[Param]) -> str:
    """The ``--help`` text: what the node does and every parameter with its default."""
    lines = [f"usage: ros2 run cyl_locator {executable} [--ros-args -r __ns:=/NS -p NAME:=VALUE "
             "--params-file FILE ...]", "", plain_text(doc.strip()), "", "parameters:"]
    for p in table:
        lines.append(f"  {p.name} = {value_text(p.default)}{'  [read-only]' if p.read_only else ''}")
        lines.append(f"      {p.text()}")
    return "\n".join(lines)


def plain_text(doc: str) -> str:
    """A docstring for a terminal: reST literals (````x````) and roles (``:func:`x```) as plain text."""
    return re.sub(r"``([^`]+)``", r"\1", re.sub(r":\w+:`~?([^`]+)`", r"\1", doc))


def _warnings_to_debug_log(node: Node) -> None:
    """Send Python warnings to the node's debug log with their place, not to the console.

    numpy warns on degenerate inputs (a pair without the laser) that the pipeline reports as failures anyway.
    """
    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int, *_: object) -> None:
        node.get_logger().debug(f"{category.__name__} at {filename}:{lineno}: {message}")
    warnings.showwarning = show


def run(factory: Callable[[], Node], executable: str, doc: str, table: Sequence[Param],
        args: list[str] | None = None, threads: int = 4) -> int:
    """Run the node ``factory`` builds until shutdown; a start-up error is printed and gives exit status 2.

    ``--help`` before any ``--ros-args`` prints :func:`usage`. Unless FASTRTPS_DEFAULT_PROFILES_FILE is
    set, Fast DDS gets the package's large-image profile (config/fastdds_large_images.xml), without which
    best-effort 1280x960 images are mostly lost.
    """
    args = list(sys.argv if args is None else args)
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if "--help" in own or "-h" in own:
        print(usage(executable, doc, table))
        return 0
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(config_file("fastdds_large_images.xml")))
    keep_freed_memory()  # each frame's image buffers reused, not faulted in again (cyl_locator.heap)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as err:  # e.g. a --params-file that is missing or not a parameter file
        print(f"[FATAL] cannot start: {str(err).split(', at ')[0]}", file=sys.stderr, flush=True)
        return 2
    node = None
    try:
        try:
            node = factory()
        except STARTUP_ERRORS as err:
            print(f"[FATAL] cannot start: {err}", file=sys.stderr, flush=True)
            return 2
        _warnings_to_debug_log(node)
        executor = PoolExecutor(num_threads=threads)
        executor.add_node(node)
        gc.freeze()  # start-up objects (imports, rclpy, OpenCV) leave the collector's work: shorter pauses
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown(timeout_sec=5.0)
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

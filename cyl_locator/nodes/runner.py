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
import warnings
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from cyl_locator.calibration import CalibrationError
from cyl_locator.nodes.parameters import ParameterError
from cyl_locator.parameter_spec import Param, value_text
from cyl_locator.paths import config_file

RCLError = rclpy_implementation.RCLError
STARTUP_ERRORS = (CalibrationError, ParameterError, OSError, ValueError)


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
        executor = MultiThreadedExecutor(num_threads=threads)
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

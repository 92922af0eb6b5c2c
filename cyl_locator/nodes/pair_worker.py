"""Stereo-pair processing shared by the locator and the recognizer: pairing, a worker thread, on-demand calls.

Images arrive on ``left/image_raw`` and ``right/image_raw`` (or their ``/compressed`` topics); complete
pairs queue (at most PENDING_PAIRS, older ones dropped and counted) for a worker thread that calls the
node's ``process``. A service call (``wait_for_result``) waits for the result of a fresh pair, with no clock
compared between machines: the pair of the capture it asked the driver for (the driver's answer names the
capture's stamp, which both images carry), or without a capture service the first pair arriving after it.
"""

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSPolicyKind, QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger

from cyl_locator.capture.stereo_sync import Frame, StereoPairer
from cyl_locator.nodes.messages import captured_stamp, stamp_ns, stamp_text
from cyl_locator.parameter_spec import Param

PENDING_PAIRS = 1  # pairs waiting for the worker: a newer one sets an older aside (counted), the freshest is next
RECENT_PAIRS = 2  # pairs (on demand, unprocessed) and results kept for a capture answer that comes after them
CAPTURE_RETRY_S = 2.0  # on demand: capture again when the requested pair was not processed within this time
QOS_CHOICES = ("sensor_data", "reliable")
TRANSPORTS = {"raw": (Image, "image_raw"), "compressed": (CompressedImage, "image_raw/compressed")}


def pairing_parameters(capture_default: str = "camera_driver/capture") -> tuple[Param, ...]:
    """The parameters of pairing and on-demand capture (the same names in every node that pairs)."""
    return (
        Param("capture_service", capture_default, "a request calls this Trigger service for a fresh pair "
              "(relative to the namespace; on demand it waits for it, in continuous mode only if it is there; "
              "empty: do not call, take the first pair arriving after the request)", read_only=True),
        Param("approximate_sync", False, "pair images whose stamps differ by up to the tolerance (else: identical)",
              read_only=True),
        Param("approximate_sync_tolerance_seconds", 0.01, "largest stamp difference of an approximate pair (s)",
              low=0.0, high=1.0, read_only=True),
        Param("queue_size", 5, "images per side waiting for a partner", low=1, high=100, read_only=True),
        Param("max_frame_age_s", 2.0, "in continuous mode, images older than this on arrival are stale and "
              "dropped (s; the driver's and this node's clocks must agree; 0: never, e.g. for a bag replayed with "
              "its recorded stamps). On demand a pair is fresh by its capture, whatever its stamp", low=0.0,
              high=3600.0),
        Param("image_qos", "sensor_data", "QoS of the image subscriptions", choices=QOS_CHOICES, read_only=True),
        Param("image_transport", "raw", "raw: sensor_msgs/Image on <side>/image_raw; compressed: "
              "sensor_msgs/CompressedImage on <side>/image_raw/compressed (image_transport's compressed transport; "
              "PNG is lossless and keeps 16 bits, JPEG is lossy and warned about in /diagnostics)",
              choices=TRANSPORTS, read_only=True),
    )


def image_qos(p: dict) -> QoSProfile:
    """The QoS of the image (and camera_info) subscriptions the ``image_qos`` parameter names."""
    return qos_profile_sensor_data if p["image_qos"] == "sensor_data" else QoSProfile(depth=5)


def _policy_name(kind: object) -> str:
    """The name of a QoS policy kind (RELIABILITY, DURABILITY, ...), or what was given if unknown."""
    try:
        return QoSPolicyKind(int(kind)).name
    except (TypeError, ValueError):
        return f"policy {kind}"


@dataclass
class Waiter:
    """A request waiting for a result on fresh data.

    Fresh: stamped at or after ``since_stamp_ns`` (ns, the first capture the driver made for it: its pair
    or a later one, by the driver's own clock) or, with ``by_arrival``, arrived at or after ``after_ns``
    (this process's monotonic clock).
    """

    after_ns: int
    by_arrival: bool
    since_stamp_ns: int | None = None
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None

    def wants(self, stamp_ns: int, arrived_ns: int) -> bool:
        """Whether this request waits for data stamped ``stamp_ns`` that arrived at ``arrived_ns``."""
        if self.since_stamp_ns is not None and stamp_ns >= self.since_stamp_ns:
            return True
        return self.by_arrival and arrived_ns >= self.after_ns


class Waiters:
    """Requests waiting for the result of data (a pair, a cloud) that is fresh for them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiting: list[Waiter] = []

    def add(self, by_arrival: bool = True) -> Waiter:
        """A waiter for data arriving from now on (``by_arrival``), or only for the stamps it is told later."""
        waiter = Waiter(after_ns=time.monotonic_ns(), by_arrival=by_arrival)
        with self._lock:
            self._waiting.append(waiter)
        return waiter

    def expect(self, waiter: Waiter, stamp_ns: int | None) -> None:
        """``waiter`` wants data stamped ``stamp_ns`` (its capture's) or later; None: all arriving from now on."""
        with self._lock:
            if stamp_ns is None:
                waiter.by_arrival, waiter.after_ns = True, time.monotonic_ns()
            elif waiter.since_stamp_ns is None:  # a capture made again is later still
                waiter.since_stamp_ns = stamp_ns

    def wanted(self, stamp_ns: int, arrived_ns: int) -> bool:
        """Whether a request waits for this data."""
        with self._lock:
            return any(w.wants(stamp_ns, arrived_ns) for w in self._waiting)

    def deliver(self, stamp_ns: int, arrived_ns: int, reply: dict) -> None:
        """Hand ``reply`` to every request that waits for this data."""
        with self._lock:
            for waiter in [w for w in self._waiting if w.wants(stamp_ns, arrived_ns)]:
                waiter.reply = reply
                waiter.done.set()
                self._waiting.remove(waiter)

    def remove(self, waiter: Waiter) -> None:
        """Forget a request that gave up."""
        with self._lock:
            if waiter in self._waiting:
                self._waiting.remove(waiter)


class PairWorker:
    """Pairs a node's stereo images and runs ``process(left, right) -> reply`` on a worker thread."""

    def __init__(self, node: Node, p: dict, process: Callable[[Frame, Frame], dict], continuous: Callable[[], bool],
                 name: str) -> None:
        self.node, self.p, self._process, self._continuous = node, p, process, continuous
        tolerance = p["approximate_sync_tolerance_seconds"] if p["approximate_sync"] else 0.0
        self.pairer = StereoPairer(tolerance_ns=round(tolerance * 1e9), queue_size=p["queue_size"])
        self.received = {"left": 0, "right": 0}
        self.busy_drops = 0
        self.last_image_s = 0.0
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: deque[tuple[Frame, Frame, int]] = deque()  # left, right, arrival (monotonic ns)
        self._recent: deque[tuple[Frame, Frame, int]] = deque(maxlen=RECENT_PAIRS)  # on demand, not yet wanted
        self._results: deque[tuple[int, int, dict]] = deque(maxlen=RECENT_PAIRS)  # stamp, arrival, reply
        self.waiters = Waiters()
        self._running = True
        qos = image_qos(p)
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
        images = ReentrantCallbackGroup()  # both sides at once; the pairer has its lock (see nodes/callbacks.py)
        self._pairing = threading.Lock()
        msg_type, topic = TRANSPORTS[p["image_transport"]]
        for side in ("left", "right"):
            node.create_subscription(msg_type, f"{side}/{topic}", lambda msg, s=side: self._on_image(s, msg), qos,
                                     callback_group=images, event_callbacks=events)
        self.capture_client = (node.create_client(Trigger, p["capture_service"],
                                                  callback_group=MutuallyExclusiveCallbackGroup())
                               if p["capture_service"] else None)
        self._worker = threading.Thread(target=self._work, name=f"{name}-worker", daemon=True)
        self._worker.start()

    def _on_incompatible_qos(self, event: object) -> None:
        policy = _policy_name(getattr(event, "last_policy_kind", None))
        self.node.get_logger().warning(
            f"image subscription ({self.p['image_qos']}) is incompatible with a publisher's QoS: {policy} differs "
            f"({event.total_count} so far); set image_qos to match the camera driver (sensor_data = best effort)")

    def _on_image(self, side: str, msg: Image | CompressedImage) -> None:
        arrived_ns = time.time_ns()
        with self._pairing:
            self.received[side] += 1
            self.last_image_s = time.monotonic()
            # on demand a pair is fresh by its capture, so the driver's clock need not agree with this one
            self.pairer.max_age_ns = (round(self.p["max_frame_age_s"] * 1e9) or None) if self._continuous() else None
            pair = self.pairer.add(side, Frame(stamp_ns(msg.header.stamp), arrived_ns, msg))
        if pair is None:
            return
        entry = (*pair, time.monotonic_ns())
        with self._lock:
            if self._continuous() or self.waiters.wanted(pair[0].stamp_ns, entry[2]):
                self._enqueue(entry)
            else:  # perhaps the pair of a capture whose answer has not come yet
                self._recent.append(entry)

    def _enqueue(self, entry: tuple[Frame, Frame, int], first: bool = False) -> None:
        """Queue a pair for the worker (the lock held; ``first``: next), setting one aside when it lags.

        The pair set aside (the oldest, or with ``first`` the newest) is counted and kept in ``_recent``,
        in case a request is told its stamp a moment later.
        """
        if first:
            self._pending.appendleft(entry)
        else:
            self._pending.append(entry)
        if len(self._pending) > PENDING_PAIRS:
            self._recent.append(self._pending.pop() if first else self._pending.popleft())
            self.busy_drops += 1
        self._wake.notify()

    def _take_recent(self, waiter: Waiter) -> None:
        """What ``waiter`` wants of what came before the driver's answer: a result, else a pair to queue."""
        with self._lock:
            for stamp, arrived, reply in self._results:
                if waiter.wants(stamp, arrived):
                    self.waiters.deliver(stamp, arrived, reply)
                    return
            for entry in [e for e in self._recent if waiter.wants(e[0].stamp_ns, e[2])]:
                self._recent.remove(entry)
                self._enqueue(entry, first=True)

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._running and not self._pending:
                    self._wake.wait(timeout=0.5)
                if not self._running:
                    return
                left, right, arrived = self._pending.popleft()
            reply = self._process(left, right)
            with self._lock:  # with the result kept, a request told the stamp a moment later still gets it
                self.waiters.deliver(left.stamp_ns, arrived, reply)
                self._results.append((left.stamp_ns, arrived, reply))

    def wait_for_result(self, timeout_s: float, on_demand: bool) -> tuple[dict | None, str]:
        """(reply, '') for a fresh pair, or (None, why not) within ``timeout_s``.

        The pair of the capture this call asks the driver for: on demand always (waiting for the service),
        in continuous mode when the service is there; else the first pair that arrives after the call.
        """
        capture = self.capture_client is not None and (on_demand or self.capture_client.service_is_ready())
        waiter = self.waiters.add(by_arrival=not capture)
        deadline = time.monotonic() + timeout_s
        reason = ""
        if capture:
            # a pair may be lost on the way (best-effort images): ask again until one is processed
            while not reason and not waiter.done.is_set() and time.monotonic() < deadline:
                reason, stamp = self._request_capture(deadline)
                if not reason:
                    self.waiters.expect(waiter, stamp)
                    self._take_recent(waiter)
                    waiter.done.wait(timeout=max(0.0, min(CAPTURE_RETRY_S, deadline - time.monotonic())))
        if not reason and not waiter.done.wait(timeout=max(0.0, deadline - time.monotonic())):
            reason = self._no_result_reason(timeout_s, waiter)
        self.waiters.remove(waiter)
        return (None, reason) if reason else (waiter.reply, "")

    def _request_capture(self, deadline: float) -> tuple[str, int | None]:
        """Ask the driver for a fresh pair (waiting for its service until ``deadline``).

        ('', the capture's stamp or None when the answer does not name it) when it captured one, else (why, None).
        """
        if not self.capture_client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            return f"camera driver's capture service {self.capture_client.srv_name} is not available", None
        done = threading.Event()
        future = self.capture_client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout=max(0.0, deadline - time.monotonic())):
            return f"camera driver did not answer {self.capture_client.srv_name} in time", None
        answer = future.result()
        if not answer.success:
            return f"camera driver could not capture: {answer.message}", None
        return "", captured_stamp(answer.message)

    def _no_result_reason(self, timeout_s: float, waiter: Waiter) -> str:
        with self._pairing:
            return self._pairing_problem(timeout_s, waiter)

    def _pairing_problem(self, timeout_s: float, waiter: Waiter) -> str:
        waiting = self.pairer.waiting()
        if not any(self.received.values()):
            return f"no images received within {timeout_s} s (is the camera driver running in this namespace?)"
        if self.pairer.dropped["stale"] and not self.pairer.paired:
            return f"only stale images received (older than max_frame_age_s={self.p['max_frame_age_s']} s)"
        # the closest the waiting frames came; the last mismatch depends on which side arrived last
        mismatch = self.pairer.nearest_waiting_mismatch_ns()
        mismatch = self.pairer.last_mismatch_ns if mismatch is None else mismatch
        if any(waiting.values()) and mismatch is not None:
            return (f"no synchronised pair within {timeout_s} s: left and right stamps differ by "
                    f"{mismatch / 1e6:.1f} ms ({dict(self.pairer.dropped)} dropped)")
        if waiter.since_stamp_ns is not None:
            return (f"no pair of the camera driver's capture (stamped {stamp_text(waiter.since_stamp_ns)}) or "
                    f"later was received and processed within {timeout_s} s "
                    f"({dict(self.pairer.dropped, busy=self.busy_drops)} dropped)")
        return f"no fresh stereo pair processed within {timeout_s} s"

    def close(self) -> None:
        """Stop the worker thread."""
        with self._lock:
            self._running = False
            self._wake.notify_all()
        self._worker.join(timeout=5.0)

"""Stereo pairs from a rosbag2 recording (MCAP or sqlite3, as ``ros2 bag record`` writes them), no ROS.

Read with ``rosbags`` (pure Python; ``pip install rosbags`` on a cell PC); the camera driver's ``bag``
source replays them. A topic ending in ``/compressed`` holds sensor_msgs/CompressedImage, any other
sensor_msgs/Image. Left and right images are paired by identical header stamp, in stamp order; each pair
carries the camera infos recorded next to its images (``<image topic's namespace>/camera_info``, the
image_pipeline convention) with the same stamp, else the latest before it, when such topics were recorded.
"""

import heapq
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cyl_locator.calibration.files import camera_info_document
from cyl_locator.capture.image_messages import EncodingError, to_bgr_or_mono
from cyl_locator.capture.pair_source import Shot
from cyl_locator.parameter_spec import Param

IMAGE_TYPES = {False: "sensor_msgs/msg/Image", True: "sensor_msgs/msg/CompressedImage"}
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
WAITING = 50  # images per side waiting for a partner
WINDOW = 8  # complete pairs held back to come out in stamp order
KEPT_INFOS = 100  # camera infos kept per side, by stamp


class BagError(ValueError):
    """A bag that cannot be replayed: missing, unreadable, or without the topics asked for."""


@dataclass
class BagPair:
    """One synchronised pair: its stamp (ns), the two image messages and their camera infos (or None)."""

    stamp_ns: int
    images: tuple[Any, Any]
    infos: tuple[Any, Any] | None


def info_topic(image_topic: str) -> str:
    """The camera_info next to an image topic: /ns/left/image_raw[/compressed] -> /ns/left/camera_info."""
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


def _keep(store: dict[int, Any], stamp: int, msg: Any, limit: int) -> None:
    """Add ``msg`` under ``stamp``, dropping the oldest beyond ``limit``."""
    store[stamp] = msg
    while len(store) > limit:
        del store[min(store)]


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


class BagPairs:
    """The synchronised pairs of ``left_topic`` and ``right_topic`` in a bag folder (or .mcap / .db3 file)."""

    def __init__(self, path: str | Path, left_topic: str, right_topic: str, infos: tuple[str, str] | None = None,
                 with_infos: bool = True) -> None:
        try:
            from rosbags.highlevel import AnyReader  # noqa: PLC0415 (optional: only bag replay needs it)
        except ImportError:
            raise BagError("reading bags needs the 'rosbags' package: pip install rosbags") from None
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        self.topics = (left_topic, right_topic)
        self.info_topics = (infos or tuple(info_topic(t) for t in self.topics)) if with_infos else None
        bag = self.path if self.path.is_dir() else self.path.parent
        try:
            self._reader = AnyReader([bag])
            self._reader.open()
        except Exception as err:  # rosbags raises its own errors and OSError, KeyError, TypeError... on bad bags
            raise BagError(f"{self.path}: not a readable rosbag2 bag ({type(err).__name__}: {err})") from None
        self._connections = {c.topic: c for c in self._reader.connections}
        try:
            for topic in self.topics:
                self._check(topic, IMAGE_TYPES[topic.endswith("/compressed")])
            for topic in self.info_topics or ():
                self._check(topic, INFO_TYPE)
        except BagError:
            self._reader.close()
            raise

    def _check(self, topic: str, msgtype: str) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(f"{self.path}: no topic {topic} (recorded: {', '.join(sorted(self._connections))})")
        if connection.msgtype != msgtype:
            raise BagError(f"{self.path}: {topic} holds {connection.msgtype}, not {msgtype}")

    def __iter__(self) -> Iterator[BagPair]:
        """The pairs in stamp order, streamed: memory stays bounded whatever the bag's length.

        Images wait at most WAITING per side for their partner (the oldest are dropped); complete pairs
        are held back WINDOW deep so that slightly out-of-order recordings and camera infos written just
        after their image still come out right.
        """
        waiting: dict[str, dict[int, Any]] = {t: {} for t in self.topics}
        infos: dict[str, dict[int, Any]] = {t: {} for t in self.info_topics or ()}
        ready: list[tuple[int, int, Any, Any]] = []
        connections = [self._connections[t] for t in (*self.topics, *(self.info_topics or ()))]
        for count, (connection, _, raw) in enumerate(self._reader.messages(connections=connections)):
            msg, topic = self._reader.deserialize(raw, connection.msgtype), connection.topic
            if topic in infos:
                _keep(infos[topic], _stamp(msg), msg, KEPT_INFOS)
                continue
            stamp, other = _stamp(msg), self.topics[1 - self.topics.index(topic)]
            partner = waiting[other].pop(stamp, None)
            if partner is None:
                _keep(waiting[topic], stamp, msg, WAITING)
                continue
            left, right = (msg, partner) if topic == self.topics[0] else (partner, msg)
            heapq.heappush(ready, (stamp, count, left, right))
            if len(ready) > WINDOW:
                yield self._pair(heapq.heappop(ready), infos)
        while ready:
            yield self._pair(heapq.heappop(ready), infos)

    def _pair(self, item: tuple[int, int, Any, Any], infos: dict[str, dict[int, Any]]) -> BagPair:
        stamp, _, left, right = item
        if self.info_topics is None:
            return BagPair(stamp, (left, right), None)
        found = []
        for topic in self.info_topics:
            by_stamp = infos[topic]
            earlier = [s for s in by_stamp if s <= stamp]
            found.append(by_stamp.get(stamp) or (by_stamp[max(earlier)] if earlier else None))
        return BagPair(stamp, (left, right), (found[0], found[1]) if None not in found else None)

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()


MAX_WAIT_S = 10.0  # a longer gap in a recording is replayed as this long

BAG_PARAMS = (
    Param("bag_path", "", "bag source: the rosbag2 recording (folder, .mcap or .db3)", read_only=True),
    Param("bag_left_topic", "/stereo/left/image_raw", "bag source: the left image topic (ending in /compressed: "
          "CompressedImage)", read_only=True),
    Param("bag_right_topic", "/stereo/right/image_raw", "bag source: the right image topic", read_only=True),
    Param("bag_left_info_topic", "", "bag source: a recorded left camera_info topic to publish instead of the "
          "driver's calibration (with bag_right_info_topic; empty: the driver's calibration)", read_only=True),
    Param("bag_right_info_topic", "", "bag source: the recorded right camera_info topic", read_only=True),
    Param("bag_rate", 1.0, "bag source, free run: playback speed of the recorded timing (1: as recorded); 0: no "
          "timing of its own (a pair per rate_hz tick, or per ~/capture on demand)", low=0.0, high=100.0),
    Param("bag_loop", False, "bag source: start again after the last pair"),
    Param("bag_restamp", False, "bag source: stamp pairs now instead of with their recorded stamps"),
)


class BagSource:
    """The camera driver's ``bag`` source: a recording's synchronised pairs, in stamp order."""

    has_ground_truth = False

    def __init__(self, values: dict[str, Any]) -> None:
        if not values["bag_path"]:
            raise ValueError("source 'bag' needs bag_path")
        infos = (values["bag_left_info_topic"], values["bag_right_info_topic"])
        if bool(infos[0]) != bool(infos[1]):
            raise ValueError("bag_left_info_topic and bag_right_info_topic go together")
        self._open = lambda: BagPairs(values["bag_path"], values["bag_left_topic"], values["bag_right_topic"],
                                      infos if infos[0] else None, with_infos=bool(infos[0]))
        try:
            self._bag = self._open()
        except BagError as err:
            raise ValueError(str(err)) from None
        self._pairs = iter(self._bag)
        self.rate, self.loop, self.restamp = values["bag_rate"], values["bag_loop"], values["bag_restamp"]
        self._start: tuple[float, int] | None = None  # (monotonic s, recorded ns) of the first pair played
        self._closed = threading.Event()

    @property
    def paced(self) -> bool:
        """Free run follows the recorded timing (bag_rate > 0)."""
        return self.rate > 0

    def capture(self, now: Callable[[], Any]) -> Shot | None:
        """The next pair (waiting for its time when paced); None after the last one (without loop)."""
        pair = next(self._pairs, None)
        if pair is None and self.loop:
            self._bag.close()
            self._bag = self._open()
            self._pairs, self._start = iter(self._bag), None
            pair = next(self._pairs, None)
        if pair is None:
            return None
        if self.paced:
            if self._start is None:
                self._start = (time.monotonic(), pair.stamp_ns)
            due = self._start[0] + (pair.stamp_ns - self._start[1]) / 1e9 / self.rate
            wait = due - time.monotonic()
            if wait > MAX_WAIT_S:
                self._start = (self._start[0] - (wait - MAX_WAIT_S), self._start[1])
                wait = MAX_WAIT_S
            if wait > 0 and self._closed.wait(wait):
                return None
        try:
            left, right = (to_bgr_or_mono(m) for m in pair.images)
        except EncodingError as err:
            raise OSError(f"recorded image not decodable: {err}") from None
        infos = None if pair.infos is None else tuple(camera_info_document(i) for i in pair.infos)
        return Shot(left, right, now(), recorded_ns=None if self.restamp else pair.stamp_ns, infos=infos)

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Follow bag_rate, bag_loop and bag_restamp."""
        self.rate, self.loop, self.restamp = values["bag_rate"], values["bag_loop"], values["bag_restamp"]
        self._start = None
        return None

    def close(self) -> None:
        """Stop waiting and close the bag."""
        self._closed.set()
        self._bag.close()

"""Stereo pairs from a rosbag2 recording (MCAP or sqlite3, as ``ros2 bag record`` writes them), without ROS.

Read with ``rosbags`` (pure Python; ``pip install rosbags`` on a cell PC). A topic ending in
``/compressed`` holds sensor_msgs/CompressedImage, any other sensor_msgs/Image. Left and right images
are paired by identical header stamp, in stamp order; each pair carries the camera infos recorded next
to its images (``<image topic's namespace>/camera_info``, the image_pipeline convention) with the same
stamp, else the latest before it, when such topics were recorded.
"""

import heapq
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def _keep(store: dict[int, Any], stamp: int, msg: Any, limit: int) -> int:
    """Add ``msg`` under ``stamp``, dropping the oldest beyond ``limit``; how many were dropped."""
    store[stamp] = msg
    dropped = 0
    while len(store) > limit:
        del store[min(store)]
        dropped += 1
    return dropped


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
        except Exception as err:
            raise BagError(f"{self.path}: not a readable rosbag2 bag ({type(err).__name__}: {err})") from None
        self._connections = {c.topic: c for c in self._reader.connections}
        for topic in self.topics:
            self._check(topic, IMAGE_TYPES[topic.endswith("/compressed")])
        if self.info_topics is not None:
            for topic in self.info_topics:
                self._check(topic, INFO_TYPE)

    def _check(self, topic: str, msgtype: str) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(f"{self.path}: no topic {topic} (recorded: {', '.join(sorted(self._connections))})")
        if connection.msgtype != msgtype:
            raise BagError(f"{self.path}: {topic} holds {connection.msgtype}, not {msgtype}")

    def __iter__(self) -> Iterator[BagPair]:
        """The pairs in stamp order, streamed: memory stays bounded whatever the bag's length.

        Images wait at most WAITING per side for their partner (the oldest are dropped and counted in
        ``unpaired``); complete pairs are held back WINDOW deep so that slightly out-of-order recordings
        and camera infos written just after their image still come out right.
        """
        waiting: dict[str, dict[int, Any]] = {t: {} for t in self.topics}
        infos: dict[str, dict[int, Any]] = {t: {} for t in self.info_topics or ()}
        ready: list[tuple[int, int, Any, Any]] = []
        self.unpaired = 0
        connections = [self._connections[t] for t in (*self.topics, *(self.info_topics or ()))]
        for count, (connection, _, raw) in enumerate(self._reader.messages(connections=connections)):
            msg, topic = self._reader.deserialize(raw, connection.msgtype), connection.topic
            if topic in infos:
                _keep(infos[topic], _stamp(msg), msg, KEPT_INFOS)
                continue
            stamp, other = _stamp(msg), self.topics[1 - self.topics.index(topic)]
            partner = waiting[other].pop(stamp, None)
            if partner is None:
                self.unpaired += _keep(waiting[topic], stamp, msg, WAITING)
                continue
            left, right = (msg, partner) if topic == self.topics[0] else (partner, msg)
            heapq.heappush(ready, (stamp, count, left, right))
            if len(ready) > WINDOW:
                yield self._pair(heapq.heappop(ready), infos)
        while ready:
            yield self._pair(heapq.heappop(ready), infos)
        self.unpaired += sum(len(w) for w in waiting.values())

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

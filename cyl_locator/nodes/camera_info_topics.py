"""The stereo rig from ``left/camera_info`` and ``right/camera_info`` (calibration_source: topics).

The image_pipeline way: any stereo driver publishes a CameraInfo next to each image, with the stereo
calibrator's K, D, R, P (the right P carries -fx·B). The rig is rebuilt whenever the pair changes and
checked as a calibration file is (cyl_locator.calibration.camera_info_pair_rig). A pair of images uses
the camera infos with its own stamp; as the infos come on their own topics they may arrive after the
images, so a pair waits up to INFO_WAIT_S for them while none is newer than it (if the pair before
found its own). A driver whose infos do not carry their images' stamps gets the latest ones, unwaited.
"""

import threading
from collections import OrderedDict

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import CameraInfo

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.files import CameraInfoPair
from cyl_locator.nodes.messages import stamp_ns

KEEP = 20  # camera infos kept per side, by stamp
INFO_WAIT_S = 0.3  # a pair's wait for camera infos with its stamp (s)


class CameraInfoRig:
    """Subscribes the two camera_info topics of ``node``; :meth:`rig_for` gives the rig of a pair's stamp."""

    def __init__(self, node: Node, qos: QoSProfile) -> None:
        self.node = node
        self.topics = {side: node.resolve_topic_name(f"{side}/camera_info") for side in ("left", "right")}
        self.pair = CameraInfoPair((self.topics["left"], self.topics["right"]), "camera_info pair")
        self._infos: dict[str, OrderedDict[int, CameraInfo]] = {"left": OrderedDict(), "right": OrderedDict()}
        self._arrived = threading.Condition()
        self._stamped = False  # the last pair found infos with its own stamp: the next one waits for its own
        group = ReentrantCallbackGroup()  # _on_info holds its own lock (see nodes/callbacks.py)
        for side in ("left", "right"):
            node.create_subscription(CameraInfo, f"{side}/camera_info", lambda msg, s=side: self._on_info(s, msg),
                                     qos, callback_group=group)

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        with self._arrived:
            infos = self._infos[side]
            infos[stamp_ns(msg.header.stamp)] = msg
            while len(infos) > KEEP:
                infos.popitem(last=False)
            self._arrived.notify_all()

    def _infos_for(self, stamp: int) -> list[CameraInfo | None]:
        """The left and right infos stamped ``stamp``, waited for while they may still come, else the latest."""
        def pending() -> bool:
            return any(not infos or (self._stamped and stamp not in infos and max(infos) < stamp)
                       for infos in self._infos.values())

        with self._arrived:
            self._arrived.wait_for(lambda: not pending(), INFO_WAIT_S)
            own = [self._infos[s].get(stamp) for s in ("left", "right")]
            self._stamped = None not in own
            return [o or next(reversed(self._infos[s].values()), None)
                    for o, s in zip(own, ("left", "right"), strict=True)]

    def rig_for(self, stamp: int) -> tuple[StereoRig | None, str]:
        """(rig, '') for images stamped ``stamp`` (ns), or (None, why not)."""
        pair = self._infos_for(stamp)
        if None in pair:
            missing = " and ".join(self.topics[s] for s, m in zip(("left", "right"), pair, strict=True) if m is None)
            return None, f"no camera_info received on {missing} (calibration_source: topics)"
        previous = self.pair.rig
        if self.pair.update(*pair):
            rig, log = self.pair.rig, self.node.get_logger()
            if rig is None:
                log.error(self.pair.error)
            elif previous is None:
                log.info(f"calibration from {rig.source}: {rig.left.width}x{rig.left.height}, "
                         f"baseline {1e3 * rig.baseline:.2f} mm")
            else:
                log.warning(f"calibration changed ({self.pair.changes} so far): baseline "
                            f"{1e3 * previous.baseline:.2f} -> {1e3 * rig.baseline:.2f} mm, fx "
                            f"{previous.left.K[0, 0]:.2f} -> {rig.left.K[0, 0]:.2f} px")
        return self.pair.rig, self.pair.error

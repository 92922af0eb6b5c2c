"""The camera driver's sources of stereo pairs: replayed files, OpenCV devices, rosbag2 recordings, the simulator.

Each source brings its own parameters (``files_*``, ``opencv.*``, ``bag_*``, ``sim.*``), all declared by the driver
whatever the source. The simulated cell's source lives in the simulator (``cyl_locator.sim.camera_source``,
its parameters in ``cyl_locator.sim.camera_parameters``); this is the one place of the product that names it.
"""

from collections.abc import Callable
from typing import Any

from cyl_locator.calibration import StereoRig
from cyl_locator.capture.bag import BAG_PARAMS, BagSource
from cyl_locator.capture.files import FILES_PARAMS, FilesSource
from cyl_locator.capture.opencv_camera import OPENCV_PARAMS, OpenCVSource
from cyl_locator.capture.pair_source import PairSource
from cyl_locator.parameter_spec import Param

SOURCES = ("sim", "files", "opencv", "bag")


def source_parameters() -> tuple[Param, ...]:
    """The parameters of every source (the simulated source's from their description, not the simulator)."""
    from cyl_locator.sim.camera_parameters import PARAMETERS  # noqa: PLC0415, TID251 (the sim source's registration)
    return (*FILES_PARAMS, *PARAMETERS, *OPENCV_PARAMS, *BAG_PARAMS)


def open_source(name: str, values: dict[str, Any], rig: StereoRig, warn: Callable[[str], None]) -> PairSource:
    """The source ``name`` set up from the driver's parameter ``values`` (read live: later changes apply).

    ``rig`` is the calibration the driver publishes; ``warn`` logs a recoverable problem. ValueError or
    OSError when the source cannot start.
    """
    if name == "files":
        return FilesSource(values)
    if name == "opencv":
        return OpenCVSource(values)
    if name == "bag":
        return BagSource(values)
    if name == "sim":  # the simulator, imported only for this source
        from cyl_locator.sim.camera_source import SimSource  # noqa: PLC0415, TID251 (the sim source's registration)
        return SimSource(values, rig, warn)
    raise ValueError(f"unknown source {name!r}; one of {', '.join(SOURCES)}")

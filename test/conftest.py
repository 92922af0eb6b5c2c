"""Test configuration: ROS traffic stays on loopback in a per-run DDS domain; shared sim fixtures."""

import os

# Before anything imports rclpy: loopback-only discovery and a domain of this run's own.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.pop("ROS_LOCALHOST_ONLY", None)
# two pytest-xdist workers (gw0, gw1) never share a domain: the worker's number picks the parity
os.environ["ROS_DOMAIN_ID"] = str(1 + 2 * (os.getpid() % 50)
                                  + int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")) % 2)
# full-size images through shared memory, UDP on loopback only (see the profile)
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = os.path.join(os.path.dirname(__file__), os.pardir, "config",
                                                            "fastdds_localhost.xml")

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from cyl_locator.calibration import CameraModel, StereoRig, save_stereo_yaml
from cyl_locator.locate.pipeline import warm_up
from cyl_locator.sim.render import Renderer
from cyl_locator.sim.scene import load_sim_config


def pytest_configure(config: pytest.Config) -> None:
    """The locator's kernels compiled into numba's cache once, before the workers start: after an edit of the
    locator that takes some tens of seconds, which no node's or client's timeout in a test should absorb."""
    if not hasattr(config, "workerinput"):
        warm_up()


# The modules that take longest (seconds of one worker, idle, 2026-12-25), run first so that the two workers end
# together: `make test` hands each worker whole modules in collection order (--no-loadscope-reorder), and a
# long module started last leaves the other worker idle until it ends. A stale list costs time, never a test.
LONGEST_FIRST = ("test_cell.py",            # 127
                 "test_locate_family.py",   # 102
                 "test_nodes.py",           # 89
                 "test_demo.py",            # 88
                 "test_packaging.py",       # 73
                 "test_cell_coarse.py",     # 64
                 "test_handeye.py",         # 49
                 "test_locate.py",          # 46
                 "test_bag_replay.py",      # 43
                 "test_stereo_calibration.py",  # 41
                 "test_fuzz_sample.py")     # 40


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The modules of ``LONGEST_FIRST`` in its order, then the others as collected (a stable sort)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def pytest_report_header(config: pytest.Config) -> str:
    return (f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}")


@pytest.fixture
def fresh_cell(cell):
    """A simulated-cell test starts from the cell as it came up: no faults, the grasp parameters as started.

    For modules whose ``cell`` fixture is (Cell, client), marked ``usefixtures("fresh_cell")``.
    """
    from ros_processes import restore_parameters, run_time_parameters  # noqa: PLC0415 (ROS only where needed)

    from cyl_locator.nodes.grasp import parameter_table  # noqa: PLC0415
    c, client = cell
    started = run_time_parameters(client, "/grasp", parameter_table())
    yield
    c.robot(cmd="clear")
    c.laser_fault("none")
    restore_parameters(client, "/grasp", started)


@pytest.fixture(scope="session")
def sim_config():
    """The simulator's default configuration and rig (1280 x 960)."""
    return load_sim_config()


@pytest.fixture(scope="session")
def renderer(sim_config):
    return Renderer(sim_config.rig, sim_config.template.sensor.supersample)


def raising_once(real: Callable[..., object], error: Exception) -> Callable[..., object]:
    """``real`` with a defect injected: its first call raises ``error``, every later call is ``real``'s."""
    calls = []

    def broken_once(*args: object, **kwargs: object) -> object:
        calls.append(1)
        if len(calls) == 1:
            raise error
        return real(*args, **kwargs)

    return broken_once


def scaled_rig(rig: StereoRig, factor: float) -> StereoRig:
    """The same rig with images scaled by ``factor`` (cheap renders for behavioural tests)."""

    def cam(c: CameraModel) -> CameraModel:
        K = c.K.copy()
        K[:2] *= factor
        K[0, 2] = (c.K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (c.K[1, 2] + 0.5) * factor - 0.5
        return CameraModel(K, c.dist, round(c.width * factor), round(c.height * factor), c.distortion_model)

    return StereoRig(cam(rig.left), cam(rig.right), rig.R, rig.T, source=f"{rig.source} x{factor}")


@pytest.fixture(scope="session")
def small_config(sim_config):
    """The default cell with a 320 x 240 rig."""
    return load_sim_config(rig=scaled_rig(sim_config.rig, 0.25))


@pytest.fixture(scope="session")
def small_calib(tmp_path_factory, sim_config):
    """stereo.yaml of the 320 x 240 rig."""
    path = tmp_path_factory.mktemp("calib") / "small_stereo.yaml"
    save_stereo_yaml(scaled_rig(sim_config.rig, 0.25), path)
    return path


@pytest.fixture(scope="session")
def small_renderer(small_config):
    return Renderer(small_config.rig, 2)


@pytest.fixture(scope="session")
def clean_scene(sim_config):
    """Nominal cloth roll, slightly tilted and offset, without speckle (for geometry checks)."""
    scene = sim_config.scene("cloth_roll", seed=7)
    pose = replace(scene.pose, centre=scene.pose.centre + np.array([0.008, -0.005, 0.01]),
                   normal=scene.pose.normal + np.array([0.06, -0.04, 0.0]))
    pose = replace(pose, normal=pose.normal / np.linalg.norm(pose.normal))
    return scene.with_(pose=pose, laser=replace(scene.laser, speckle_contrast=0.0))


@pytest.fixture(scope="session")
def clean_render(renderer, clean_scene):
    return renderer.render(clean_scene)

"""The shipped launch file's nodes, started as it describes them (launch_ros is not installable here), measure.

The launch file is executed with stand-ins for launch / launch_ros that record what it declares: each
node's executable, name, namespace, parameter files and condition, with every launch argument at its
default. The nodes are then started as ``ros2 launch`` would start them (``--ros-args -r __node:=NAME
-r __ns:=NS --params-file FILE``) and the locator measures once against the simulated ground truth.
"""

import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from ros_processes import Client, spawn, stop
from std_msgs.msg import String
from std_srvs.srv import Trigger

from cyl_locator.nodes.messages import stamp_ns

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "launch" / "cyl_locator.launch.py"


class _Config:
    """LaunchConfiguration: a reference to a launch argument."""

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict) -> str:
        return context[self.name]


class _If:
    """IfCondition: true when the launch argument reads true or 1, in any case (launch's rule)."""

    def __init__(self, config: _Config) -> None:
        self.config = config

    def evaluate(self, context: dict) -> bool:
        return self.config.perform(context).lower() in ("true", "1")


def _stand_ins(declared: dict, nodes: list) -> dict[str, types.ModuleType]:
    def module(name: str, **members: object) -> types.ModuleType:
        m = types.ModuleType(name)
        m.__dict__.update(members)
        return m

    def declare(name: str, default_value: str = "", description: str = "") -> str:
        declared[name] = default_value
        return name

    def node(**kw: object) -> dict:
        nodes.append(kw)
        return kw

    return {"launch": module("launch", LaunchDescription=list),
            "launch.actions": module("launch.actions", DeclareLaunchArgument=declare,
                                     OpaqueFunction=lambda function, args: nodes.append(
                                         {"opaque": lambda context: function(context, *args)})),
            "launch.conditions": module("launch.conditions", IfCondition=_If),
            "launch.substitutions": module("launch.substitutions", LaunchConfiguration=_Config),
            "launch_ros": module("launch_ros"), "launch_ros.actions": module("launch_ros.actions", Node=node),
            "ament_index_python": module("ament_index_python"),
            "ament_index_python.packages": module("ament_index_python.packages",
                                                  get_package_share_directory=lambda package: str(REPO))}


def described() -> tuple[dict, list]:
    """The launch file's arguments with their defaults, and its actions (nodes and opaque functions)."""
    declared, nodes = {}, []
    saved = {k: sys.modules.get(k) for k in _stand_ins({}, [])}
    sys.modules.update(_stand_ins(declared, nodes))
    try:
        scope: dict = {"__name__": "launch_file"}
        exec(compile(LAUNCH.read_text(), str(LAUNCH), "exec"), scope)
        scope["generate_launch_description"]()
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return declared, nodes


def launched_nodes() -> list[dict]:
    """The nodes the launch file starts with its defaults: executable, name, namespace, parameter files."""
    declared, actions = described()
    nodes = [a for a in actions if "opaque" not in a]

    def value(v: object) -> str:
        return declared[v.name] if isinstance(v, _Config) else v

    started = []
    for n in nodes:
        condition = n.get("condition")
        if condition is not None and not condition.evaluate(declared):
            continue
        started.append({"executable": n["executable"], "name": n["name"], "namespace": "/" + value(n["namespace"]),
                        "params": [Path(value(f)) for f in n["parameters"]], "package": n["package"]})
    return started


def test_the_launch_file_starts_the_three_nodes_with_the_shipped_parameter_files():
    nodes = launched_nodes()
    assert [(n["executable"], n["name"], n["namespace"]) for n in nodes] == [
        ("camera_driver", "camera_driver", "/stereo"), ("locator", "locator", "/stereo"),
        ("recognizer", "recognizer", "/stereo")]
    assert {n["package"] for n in nodes} == {"cyl_locator"}
    assert [f.name for n in nodes for f in n["params"]] == ["camera_driver.yaml", "locator.yaml", "recognizer.yaml"]
    assert all(f.is_file() and f.parent == REPO / "config" for n in nodes for f in n["params"])


def test_a_missing_parameter_file_stops_the_launch_before_any_node_starts(tmp_path):
    declared, actions = described()
    assert "opaque" in actions[0], "the check comes before every node"
    check = actions[0]["opaque"]
    assert check(declared) == []
    for name in ("driver_params", "locator_params", "recognizer_params"):
        with pytest.raises(RuntimeError, match=f"{name}:=.*no such parameter file"):
            check({**declared, name: str(tmp_path / "mistyped.yaml")})
    assert check({**declared, "recognizer": "false", "recognizer_params": str(tmp_path / "x.yaml")}) == []
    with pytest.raises(RuntimeError, match="recognizer_params"):  # launch starts it on "1" too
        check({**declared, "recognizer": "1", "recognizer_params": str(tmp_path / "x.yaml")})


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    logs = tmp_path_factory.mktemp("launch")
    procs = []
    for n in launched_nodes():
        assert len(n["params"]) == 1
        procs.append(spawn(n["executable"], n["namespace"], log=logs / f"{n['name']}.log",
                           params_file=n["params"][0], name=n["name"]))
    client = Client("launch_test_client")
    yield client, procs, logs
    client.close()
    for proc in procs:
        stop(proc)


def test_the_launched_nodes_measure_the_part_and_the_recognizer_answers(launched):
    client, procs, logs = launched
    truth = client.subscribe(PoseStamped, "/stereo/camera_driver/ground_truth")
    results = client.subscribe(String, "/stereo/locator/result")
    # the driver renders its first scene (seconds) and the locator starts: wait until pairs flow
    client.spin_until(lambda: results, 120.0, "a first result on /stereo/locator/result")
    response = client.call(Trigger, "/stereo/locator/measure", Trigger.Request(), timeout=60.0)
    reply = json.loads(response.message)
    assert response.success and reply["ok"], reply
    ns = reply["stamp"]["sec"] * 1_000_000_000 + reply["stamp"]["nanosec"]
    client.spin_until(lambda: any(stamp_ns(t.header.stamp) == ns for t in truth), 10.0, "the pair's ground truth")
    true = next(t for t in truth if stamp_ns(t.header.stamp) == ns).pose.position
    assert np.linalg.norm(np.array(reply["position"]) - [true.x, true.y, true.z]) < 5e-4
    answer = json.loads(client.call(Trigger, "/stereo/recognizer/recognize", Trigger.Request(), timeout=90.0).message)
    assert answer["ok"] and answer["objects"][0]["part"] == "unwinding_disk", answer  # the scene's default part
    ns = answer["stamp"]["sec"] * 1_000_000_000 + answer["stamp"]["nanosec"]
    client.spin_until(lambda: any(stamp_ns(t.header.stamp) == ns for t in truth), 10.0, "the pair's ground truth")
    true = next(t for t in truth if stamp_ns(t.header.stamp) == ns).pose.position
    assert np.linalg.norm(np.array(answer["objects"][0]["position"]) - [true.x, true.y, true.z]) < 0.01
    assert all(p.poll() is None for p in procs), [(logs / f).read_text()[-2000:] for f in ("locator.log",)]

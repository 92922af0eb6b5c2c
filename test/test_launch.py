"""The launch files, run as ``ros2 launch`` runs them (launch and launch_ros are not installable here).

Each launch file is executed with stand-ins for launch / launch_ros that record what it declares: its
arguments with their defaults, and the actions its OpaqueFunction returns for given arguments (nodes with
their executable, name, namespace and parameters; processes with their command). The actions are then
started as ``ros2 launch`` starts them (a node: ``--ros-args -r __node:=NAME -r __ns:=NS --params-file F``
per parameter file and a file of its own for the parameter dictionary) and must do their job: the cell
launch measures a part, the simulated cell's picks one.
"""

import json
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import yaml
from cyl_locator_interfaces.srv import Pick
from ros_processes import Client, stop
from std_srvs.srv import Trigger

from cyl_locator.launch_plan import LaunchRefusedError
from cyl_locator.parameter_files import parameter_values
from cyl_locator.paths import config_file
from cyl_locator.sim.cell_processes import sim_cell

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = REPO / "config"
FIELD = REPO / "test" / "data" / "field" / "field_a"
CELL_FILES = {"calibration_file": str(CONFIG / "stereo.yaml"), "handeye_file": str(CONFIG / "handeye.yaml")}


class _Config:
    """LaunchConfiguration: a reference to a launch argument."""

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict) -> str:
        return context[self.name]


def _stand_ins(declared: dict, setups: list) -> dict[str, types.ModuleType]:
    def module(name: str, **members: object) -> types.ModuleType:
        m = types.ModuleType(name)
        m.__dict__.update(members)
        return m

    def declare(name: str, default_value: str = "", description: str = "") -> str:
        declared[name] = default_value
        return name

    return {"launch": module("launch", LaunchDescription=list),
            "launch.actions": module("launch.actions", DeclareLaunchArgument=declare,
                                     OpaqueFunction=lambda function: setups.append(function),  # noqa: PLW0108
                                     ExecuteProcess=lambda **kw: {"process": kw},
                                     Shutdown=lambda reason="": {"shutdown": reason}),
            "launch.substitutions": module("launch.substitutions", LaunchConfiguration=_Config),
            "launch_ros": module("launch_ros"), "launch_ros.actions": module("launch_ros.actions",
                                                                            Node=lambda **kw: {"node": kw}),
            "launch_ros.substitutions": module("launch_ros.substitutions",
                                               ExecutableInPackage=lambda executable, package: BIN / executable),
            "launch_ros.parameter_descriptions": module("launch_ros.parameter_descriptions",
                                                        ParameterValue=_StringValue)}


class _StringValue:
    """ParameterValue(value, value_type=str): a value launch_ros passes as the string it is."""

    def __init__(self, value: str, value_type: type) -> None:
        assert value_type is str
        self.value = value

    def __eq__(self, other: object) -> bool:
        return other == self.value

    __hash__ = None


def described(launch_file: str) -> tuple[dict, object]:
    """The launch file's arguments with their defaults, and its setup: arguments (as given) -> actions."""
    declared, setups = {}, []
    stand_ins = _stand_ins(declared, setups)
    saved = {k: sys.modules.get(k) for k in [*stand_ins, "cyl_locator.launch_actions"]}
    sys.modules.update(stand_ins)
    sys.modules.pop("cyl_locator.launch_actions", None)  # imported anew, against the stand-ins
    try:
        path = REPO / "launch" / launch_file
        scope: dict = {"__name__": "launch_file"}
        exec(compile(path.read_text(), str(path), "exec"), scope)
        scope["generate_launch_description"]()
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return declared, lambda **arguments: setups[0]({**declared, **arguments})


def nodes_of(actions: list[dict]) -> dict[str, dict]:
    return {a["node"]["name"]: a["node"] for a in actions if "node" in a}


def start(actions: list[dict], logs: Path) -> list[subprocess.Popen]:
    """Start the actions as ros2 launch does, in order; their output in ``logs``/<name>.log."""
    procs = []
    for action in actions:
        if "process" in action:
            kw = action["process"]
            command, name = [str(c) for c in kw["cmd"]], kw["name"]
        else:
            kw = action["node"]
            name = kw["name"]
            command = [str(BIN / kw["executable"]), "--ros-args", *kw.get("ros_arguments", ()), "-r", f"__node:={name}",
                       "-r", f"__ns:={kw['namespace']}"]
            for k, parameters in enumerate(kw["parameters"]):
                path = parameters
                if isinstance(parameters, dict):  # launch_ros writes a dictionary to a file of its own
                    path = logs / f"{name}_{k}.yaml"
                    typed = {key: v.value if isinstance(v, _StringValue) else v for key, v in parameters.items()}
                    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": typed}}))
                command += ["--params-file", str(path)]
        with (logs / f"{name}.log").open("w") as log:
            procs.append(subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ)))
    return procs


def test_the_cell_launch_refuses_to_start_without_calibration_files():
    _, actions = described("cyl_locator.launch.py")
    with pytest.raises(LaunchRefusedError) as refused:
        actions()
    reasons = str(refused.value)
    assert reasons.startswith("nothing started: ")
    for node in ("camera_driver", "locator", "recognizer", "grasp"):
        assert f"{node}: no stereo calibration: give calibration_file:=" in reasons
    assert "grasp: no hand-eye: give handeye_file:=" in reasons


def test_the_cell_launch_starts_the_four_nodes_on_the_cells_files_the_arm_still():
    _, actions = described("cyl_locator.launch.py")
    nodes = nodes_of(actions(**CELL_FILES))
    assert list(nodes) == ["camera_driver", "locator", "recognizer", "grasp"]
    assert [(n["executable"], n["namespace"]) for n in nodes.values()] == [
        ("camera_driver", "/stereo"), ("locator", "/stereo"), ("recognizer", "/stereo"), ("grasp", "/")]
    assert all(n["package"] == "cyl_locator" for n in nodes.values())
    for name, node in nodes.items():
        assert node["parameters"][0] == str(CONFIG / f"{name}.yaml")
        assert node["parameters"][1]["calibration_file"] == CELL_FILES["calibration_file"]
    assert nodes["grasp"]["parameters"][1] == {**CELL_FILES, "motion_enabled": False,
                                               "locator_service": "stereo/locator/measure",
                                               "recognizer_service": "stereo/recognizer/recognize"}
    grasp = nodes_of(actions(**CELL_FILES, namespace="cell_a", recognizer="false"))["grasp"]["parameters"][1]
    assert (grasp["locator_service"], grasp["recognizer_service"]) == ("cell_a/locator/measure", "")
    assert nodes_of(actions(**CELL_FILES, motion_enabled="True"))["grasp"]["parameters"][1]["motion_enabled"] is True
    assert all("ros_arguments" not in n for n in nodes.values())
    secured = nodes_of(actions(**CELL_FILES, enclaves="true"))  # doc/security.md's enclaves, one per node
    assert {n["ros_arguments"][1] for n in secured.values()} == {f"/cyl_locator/{name}" for name in nodes}
    # another stereo driver's images and camera_info: no driver, and the rig from the topics
    nodes = nodes_of(actions(camera_driver="false", calibration_source="topics", grasp="0", recognizer="false"))
    assert list(nodes) == ["locator"] and nodes["locator"]["parameters"][1] == {"calibration_source": "topics"}


@pytest.mark.parametrize(("arguments", "words"), [
    ({"locator_params": "/nonexistent/locator.yaml"}, "locator_params:=/nonexistent/locator.yaml: No such file"),
    ({"handeye_file": "/nonexistent/handeye.yaml"}, "grasp: handeye_file /nonexistent/handeye.yaml: no such file"),
    ({"driver_params": str(CONFIG / "sim" / "camera_driver.yaml")}, "camera_driver: source: sim in"),
    ({"grasp_params": str(CONFIG / "sim" / "grasp.yaml")}, "grasp: use_design_calibration is true in"),
    ({"recognizer_params": str(CONFIG / "stereo.yaml")}, "not a ROS parameter file"),
    ({"motion_enabled": "yes"}, "motion_enabled:=yes: give true or false"),
    ({"locator_params": "/nul\0byte.yaml"}, "locator_params:=/nul"),
    ({"calibration_file": ""}, "locator: calibration_file 123: no such file"),  # see the file written below
    ({"calibration_file": ""}, "recognizer: camera_info_left and camera_info_right go together"),
    ({"calibration_source": "camera"}, "calibration_source:=camera: give file or topics"),
])
def test_the_cell_launch_refuses_what_a_cell_must_not_run_on(tmp_path, arguments, words):
    _, actions = described("cyl_locator.launch.py")
    shared = tmp_path / "shared.yaml"  # one file for several nodes, sections as rcl matches them
    shared.write_text(yaml.safe_dump({"stereo": {"locator": {"ros__parameters": {"calibration_file": 123}}},
                                      "/**/recognizer": {"ros__parameters": {"camera_info_left": str(shared)}},
                                      "/**/camera_driver": {"ros__parameters": {"calibration_file": str(shared)}}}))
    if arguments == {"calibration_file": ""}:
        arguments = {"calibration_file": "", "driver_params": str(shared), "locator_params": str(shared),
                     "recognizer_params": str(shared), "grasp": "false"}
    with pytest.raises(LaunchRefusedError, match="^.*" + words.replace("(", r"\(").replace(".", r"\.")) as refused:
        actions(**{**CELL_FILES, **arguments})
    assert "camera_driver" not in str(refused.value) or "camera_driver" in words  # its section has its file
    assert nodes_of(actions(**{**CELL_FILES, "recognizer": "false"} if "recognizer_params" in arguments
                           else CELL_FILES))  # the same launch without that one problem starts


def test_the_cell_launch_measures_a_recorded_part(tmp_path):
    """The cell launch on another renderer's pair (a files source, as a cell replays what it recorded)."""
    scene = "good_004"
    (tmp_path / "pairs").mkdir()
    (tmp_path / "pairs" / scene).symlink_to(FIELD / scene)
    driver = tmp_path / "driver.yaml"
    files = {"source": "files", "files_dir": str(tmp_path / "pairs"), "trigger": "on_demand"}
    driver.write_text(yaml.safe_dump({"/**": {"ros__parameters": files}}))
    locator = tmp_path / "locator.yaml"
    locator.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"mode": "on_demand", "measure_timeout_s": 30.0}}}))
    _, actions = described("cyl_locator.launch.py")
    planned = actions(calibration_file=str(FIELD / "stereo.yaml"), driver_params=str(driver),
                      locator_params=str(locator), namespace="fieldcell", recognizer="false", grasp="false")
    procs = start(planned, tmp_path)
    client = Client("cell_launch_client")
    try:
        response = client.call(Trigger, "/fieldcell/locator/measure", Trigger.Request(), timeout=90.0)
        reply = json.loads(response.message)
        assert response.success and reply["ok"], reply
        truth = json.loads((FIELD / scene / "truth.json").read_text())
        assert np.linalg.norm(np.array(reply["position"]) - truth["center"]) < 1e-3, reply
        assert all(p.poll() is None for p in procs)
    finally:
        client.close()
        for proc in procs:
            stop(proc)


@pytest.mark.parametrize(("arguments", "words"), [
    ({"part_pose": "[0.1, 0.2]"}, "part_pose:=[0.1, 0.2]: give [x, y, z, rx, ry, rz]"),
    ({"part_pose": "[true, 0, 0, 0, 0, 0]"}, "part_pose:="),
    ({"max_runtime_s": "nan"}, "max_runtime_s:=nan: give a time in seconds above 0"),
    ({"max_runtime_s": "-5"}, "max_runtime_s:=-5"),
    ({"recognizer": "maybe"}, "recognizer:=maybe: give true or false"),
])
def test_the_sim_cell_launch_refuses_bad_arguments(tmp_path, arguments, words):
    _, actions = described("sim_cell.launch.py")
    with pytest.raises(LaunchRefusedError, match=re.escape(words)):
        actions(work_dir=str(tmp_path / "cell"), **arguments)
    assert not (tmp_path / "cell").exists()  # refused before anything was made
    planned = actions(work_dir=str(tmp_path / "cell"), part_pose="[-0.44, -0.25, 1e-1, 0, 0, 0]")
    ursim = planned[0]["process"]["cmd"]
    assert ursim[ursim.index("--part-pose") + 1:][:6] == ["-0.44", "-0.25", "0.1", "0.0", "0.0", "0.0"]


def measure_timeouts(processes) -> dict[str, float]:
    """Each node's ``measure_timeout_s`` as it starts: its parameter files in order, then its parameters."""
    values = {}
    for process in processes:
        merged = {}
        for path in process.parameter_files:
            merged.update(parameter_values(path))
        merged.update(process.parameters)
        if "measure_timeout_s" in merged:
            values[process.name] = float(merged["measure_timeout_s"])
    return values


def test_the_grasp_node_waits_for_a_measurement_longer_than_the_locator_may_take(tmp_path):
    """Else the grasp node gives up ("no answer") on a measurement the locator is still making, and the
    locator's answer, a pose or why not, is lost: the simulated cell under load did so at its first capture."""
    shipped = {node: parameter_values(config_file(f"{node}.yaml"))["measure_timeout_s"]
               for node in ("locator", "grasp")}
    simulated = measure_timeouts(sim_cell(tmp_path))
    for timeouts in (shipped, simulated):
        assert timeouts["grasp"] >= timeouts["locator"] + 5.0, timeouts  # a margin for the answer's transfer


def test_the_sim_cell_launch_and_one_service_call_pick_a_part(tmp_path):
    declared, actions = described("sim_cell.launch.py")
    assert declared["robot_host"] == "127.0.0.1" and declared["recognizer"] == "true"
    planned = actions(work_dir=str(tmp_path / "cell"), robot_host="127.0.0.13", max_runtime_s="600")
    assert [a["process"]["name"] for a in planned if "process" in a] == ["ursim", "laser"]
    assert all(a["process"]["on_exit"] == {"shutdown": f"{a['process']['name']} ended"} for a in planned
               if "process" in a)  # the cell ends with its simulators
    assert list(nodes_of(planned)) == ["camera_driver", "locator", "recognizer", "grasp"]
    procs = start(planned, tmp_path)
    client = Client("sim_launch_client")
    try:
        response = client.call(Pick, "/grasp/pick_part", Pick.Request(), timeout=180.0)
        assert response.success and not response.refused, response.reason
        assert response.grasp_confirmed and response.part == "bobbin"
        assert all(p.poll() is None for p in procs)
    finally:
        client.close()
        for proc in reversed(procs):
            stop(proc)

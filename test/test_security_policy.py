"""The shipped SROS2 policy (config/sros2/policy.xml) against the nodes' real ROS graph.

The Fast DDS of the PyPI wheels has no security plugins, so the policy cannot be enforced here; what is
checked is that it says what doc/security.md promises (only the cell controller may move the arm) and
that it allows every topic and service the running nodes really use, so that enforcing it on an apt
install does not cut the cell apart.
"""

import fnmatch
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from rclpy.impl.implementation_singleton import rclpy_implementation
from ros_processes import Client, spawn, stop

REPO = Path(__file__).resolve().parents[1]
POLICY = REPO / "config" / "sros2" / "policy.xml"
ARM = ("/grasp/pick", "/grasp/pick_part", "/grasp/measure_in_base", "/grasp/recover", "/grasp/recover_arm",
       "/grasp/set_parameters",
       "/grasp/set_parameters_atomically")


def _resolve(name: str, ns: str, node: str) -> str:
    if name.startswith("~"):
        return f"{ns.rstrip('/')}/{node}{name[1:]}"
    return name if name.startswith("/") else f"{ns.rstrip('/')}/{name}"


def policy() -> dict[str, dict[str, list[str]]]:
    """Per enclave, the fully qualified names (or patterns) allowed for each permission."""
    out = {}
    for enclave in ET.parse(POLICY).getroot().iter("enclave"):
        allowed: dict[str, list[str]] = {"publish": [], "subscribe": [], "reply": [], "request": []}
        for profile in enclave.iter("profile"):
            for group in profile:
                for permission, value in group.attrib.items():
                    assert value == "ALLOW", "the policy only allows (DDS security denies the rest)"
                    allowed[permission] += [_resolve(e.text, profile.get("ns"), profile.get("node")) for e in group]
        out[enclave.get("path")] = allowed
    return out


def allows(patterns: list[str], name: str) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


def test_only_the_cell_controller_may_move_the_arm_or_enable_motion():
    enclaves = policy()
    assert set(enclaves) == {f"/cyl_locator/{n}" for n in ("camera_driver", "locator", "recognizer", "grasp",
                                                           "cell_controller", "operator")}
    for path, allowed in enclaves.items():
        may = [s for s in ARM if allows(allowed["request"], s)]
        assert may == (list(ARM) if path == "/cyl_locator/cell_controller" else []), path
    assert all(allows(enclaves["/cyl_locator/grasp"]["reply"], s) for s in ARM)
    assert allows(enclaves["/cyl_locator/operator"]["request"], "/grasp/get_parameters")
    assert allows(enclaves["/cyl_locator/operator"]["subscribe"], "/stereo/left/image_raw")


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    logs = tmp_path_factory.mktemp("policy")
    procs = [spawn(n, "/stereo", *(["source:=sim"] if n == "camera_driver" else []), log=logs / f"{n}.log",
                   params_file=REPO / "config" / f"{n}.yaml", name=n)
             for n in ("camera_driver", "locator", "recognizer")]
    procs.append(spawn("grasp", "/", "robot_host:=127.0.0.254", log=logs / "grasp.log",
                       params_file=REPO / "config" / "grasp.yaml", name="grasp"))
    client = Client("policy_test_client")
    yield client
    client.close()
    for proc in procs:
        stop(proc)


@pytest.mark.parametrize(("ns", "node", "service"), [("/stereo", "camera_driver", "capture"),
                                                     ("/stereo", "locator", "measure"),
                                                     ("/stereo", "recognizer", "recognize"), ("/", "grasp", "pick")])
def test_the_policy_allows_everything_the_running_node_uses(running, ns, node, service):
    n = running.node
    endpoints = {"reply": "get_service_names_and_types_by_node", "request": "get_client_names_and_types_by_node",
                 "publish": "get_publisher_names_and_types_by_node",
                 "subscribe": "get_subscriber_names_and_types_by_node"}

    def graph() -> dict[str, list[str]]:
        try:
            return {k: [name for name, _ in getattr(n, f)(node, ns)] for k, f in endpoints.items()}
        except rclpy_implementation.NodeNameNonExistentError:  # until the node is discovered
            return {}

    deadline, used, previous = time.monotonic() + 60.0, {}, None
    ready = f"{ns.rstrip('/')}/{node}/{service}"  # offered once the node is up (the recognizer builds templates first)
    while not (ready in used.get("reply", []) and used == previous) and time.monotonic() < deadline:
        settle = time.monotonic() + 0.5
        running.spin_until(lambda settle=settle: time.monotonic() > settle, 2.0, "discovery")
        previous, used = used, graph()
    assert ready in used.get("reply", []), f"{ns}/{node} did not come up"
    allowed = policy()[f"/cyl_locator/{node}"]
    missing = {k: [name for name in names if not allows(allowed[k], name)] for k, names in used.items()}
    assert not any(missing.values()), missing

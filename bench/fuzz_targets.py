"""Hostile input against the running parts: the UR simulator's sockets, the laser's serial line, the nodes.

Each invocation attacks one target in one way and prints one JSON object: what was done, what came
back, and ``problems`` (empty when the target behaved). A target behaves when it survives (still
answers a sane request afterwards), refuses what is wrong with a reason, answers within a bounded
time and logs no traceback. Exit 0 when it behaved, 1 when not. ``bench/fuzz.py`` runs every case
under its time and memory caps; ``python bench/fuzz_targets.py --list`` prints the cases.

  ursim <attack>                      cyl-ursim: RTDE frequencies, framing, dashboard, script, control
  laser_sim <attack>                  cyl-laser-sim: garbage on its control port and on its pty
  laser <device>                      cyl_locator.robot.laser against a hostile device on a pty
  startup <node> <argument set>       a node started with a bad parameter or params file: exit 2, one line
  params <node> <class>               bad run-time parameters: refused, the node unchanged and alive
  service <what>                      service calls while the sources they need are missing
"""

import contextlib
import json
import math
import os
import pty
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from cyl_locator.sim.ursim.programs import EXAMPLE_PROGRAMS
from cyl_locator.sim.ursim.servers import HEADER, recv_exact

BIN = Path(sys.executable).parent
NODES = ("camera_driver", "locator", "recognizer", "grasp")


def _env() -> dict:
    """Loopback-only ROS with a domain of this process's own (unless the caller chose one)."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 100))
    return env


def _terminate(proc: subprocess.Popen) -> str:
    """Stop a simulator subprocess (SIGTERM, SIGKILL after 10 s); its stderr."""
    proc.terminate()
    try:
        return proc.communicate(timeout=10)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[1]


def _traceback(text: str) -> list[str]:
    return ["traceback in the target's output"] if "Traceback (most recent call last)" in text else []


# ---- cyl-ursim -------------------------------------------------------------------------------------------

class URSimProcess:
    """A cyl-ursim subprocess on a loopback address of its own."""

    def __init__(self) -> None:
        self.host = f"127.0.{os.getpid() % 200 + 30}.{os.getpid() % 250 + 2}"
        self.proc = subprocess.Popen([str(BIN / "cyl-ursim"), "--host", self.host, "--rtde-port", "0",
                                      "--dashboard-port", "0", "--script-ports", "0", "--max-runtime", "60",
                                      "--robot-mode", "running", "--programs", str(EXAMPLE_PROGRAMS)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ports = json.loads(self.proc.stdout.readline())

    def connect(self, port_name: str) -> socket.socket:
        """A client connection to one of its ports."""
        return socket.create_connection((self.host, self.ports[port_name]), timeout=3.0)

    def close(self) -> str:
        """Stop it; its stderr."""
        return _terminate(self.proc)


def _rtde_request(sock: socket.socket, kind: bytes, payload: bytes = b"") -> tuple[bytes, bytes]:
    sock.sendall(HEADER.pack(len(payload) + 3, kind[0]) + payload)
    size, got = HEADER.unpack(recv_exact(sock, 3))
    return bytes([got]), recv_exact(sock, size - 3)


def _output_setup(frequency: float, names: str = "timestamp") -> bytes:
    return struct.pack(">d", frequency) + names.encode()


def _count_packages(sock: socket.socket, seconds: float) -> int:
    """Data packages received in ``seconds`` after start."""
    sock.settimeout(0.2)
    count, data, end = 0, b"", time.monotonic() + seconds
    while time.monotonic() < end:
        with contextlib.suppress(TimeoutError):
            data += sock.recv(65536)
        while len(data) >= 3:
            size, kind = HEADER.unpack(data[:3])
            if len(data) < size:
                break
            count += kind == ord("U")
            data = data[size:]
    return count


def _frequency_attack(frequency: float) -> Callable[[URSimProcess], dict]:
    """An output recipe at ``frequency``: refused (id 0, nothing streams) unless 0 < f <= 500 Hz."""
    def attack(sim: URSimProcess) -> dict:
        with sim.connect("rtde") as sock:
            _rtde_request(sock, b"V", struct.pack(">H", 2))
            _, reply = _rtde_request(sock, b"O", _output_setup(frequency))
            _rtde_request(sock, b"S")
            packages = _count_packages(sock, 0.5)
        valid = 0.0 < frequency <= 500.0
        problems = []
        if reply[0] != (1 if valid else 0):
            problems.append(f"recipe id {reply[0]} for {frequency} Hz")
        expected = 0.5 * frequency if valid else 0
        if not (0.6 * expected - 2 <= packages <= 1.1 * expected + 2):
            problems.append(f"{packages} packages in 0.5 s at {frequency} Hz (expected about {expected:.0f})")
        return {"recipe_id": reply[0], "packages_in_0.5s": packages, "problems": problems}
    return attack


def _send_and_close(port_name: str, data: bytes) -> Callable[[URSimProcess], dict]:
    """Write ``data`` to a port and close (the simulator may close first: that is fine)."""
    def attack(sim: URSimProcess) -> dict:
        sent = 0
        with sim.connect(port_name) as sock:
            sock.settimeout(5.0)
            try:
                for k in range(0, len(data), 65536):
                    sent += sock.send(data[k:k + 65536])
            except OSError:
                pass  # closed by the simulator: it refuses the input
        return {"bytes_sent": sent, "problems": []}
    return attack


def _control_line(line: bytes) -> Callable[[URSimProcess], dict]:
    """One line on the control channel: a JSON error reply (or a closed connection for an endless line)."""
    def attack(sim: URSimProcess) -> dict:
        with sim.connect("control") as sock:
            sock.settimeout(5.0)
            with contextlib.suppress(OSError):
                sock.sendall(line)
            reply = b""
            with contextlib.suppress(OSError):
                while not reply.endswith(b"\n"):
                    chunk = sock.recv(4096)
                    if not chunk:
                        break
                    reply += chunk
        problems = []
        if reply:
            answer = json.loads(reply)
            if answer.get("ok") is not False:
                problems.append(f"accepted: {answer}")
        elif len(line) <= 4096:
            problems.append("no reply to a short line")
        return {"reply": reply.decode(errors="replace")[:200], "problems": problems}
    return attack


def _still_serving(sim: URSimProcess) -> list[str]:
    """A fresh client still gets a dashboard answer and a streaming RTDE recipe."""
    try:
        with sim.connect("dashboard") as sock:
            stream = sock.makefile("rwb")
            stream.readline()
            stream.write(b"robotmode\n")
            stream.flush()
            if not stream.readline().startswith(b"Robotmode"):
                return ["the dashboard stopped answering"]
        with sim.connect("rtde") as sock:
            _rtde_request(sock, b"V", struct.pack(">H", 2))
            _rtde_request(sock, b"O", _output_setup(125.0))
            _rtde_request(sock, b"S")
            # a stall of a few hundred ms while a huge script is refused is tolerated; a dead stream is not
            if _count_packages(sock, 0.3) < 10 and _count_packages(sock, 1.0) < 60:
                return ["RTDE stopped streaming"]
    except (OSError, ConnectionError, struct.error) as err:
        return [f"not serving any more: {err}"]
    return []


def ursim_attacks() -> dict[str, Callable[[URSimProcess], dict]]:
    """Every attack on cyl-ursim, by name."""
    attacks = {f"rtde_frequency_{f}": _frequency_attack(f) for f in
               (math.nan, -1.0, 0.0, 1e-9, 500.001, 1e6, math.inf, -math.inf, 125.0, 500.0, 10.0)}
    frames = {"rtde_random_bytes": os.urandom(200_000), "rtde_header_size_0": HEADER.pack(0, ord("V")),
              "rtde_header_size_2": HEADER.pack(2, ord("O")) * 100,
              "rtde_header_65535_then_close": HEADER.pack(65535, ord("O")) + b"\x00" * 100,
              "rtde_short_output_setup": HEADER.pack(5, ord("O")) + b"\x00\x00",
              "rtde_input_recipe_bad_utf8": HEADER.pack(13, ord("I")) + b"\xff\xfe" * 5,
              "rtde_six_thousand_names": HEADER.pack(65003, ord("O"))
              + _output_setup(125.0, ",".join(["timestamp"] * 6000))[:65000],
              "rtde_data_unknown_recipe": HEADER.pack(12, ord("U")) + b"\x07" + b"\x00" * 8,
              "rtde_data_truncated": HEADER.pack(18, ord("I")) + b"speed_slider_mask" + HEADER.pack(5, ord("U"))
              + b"\x01\x00",
              "rtde_unknown_kinds": b"".join(HEADER.pack(3, k) for k in range(256)),
              "dashboard_unterminated_10MB": b"x" * 10_000_000,
              "dashboard_binary_lines": os.urandom(300_000).replace(b"\n", b"\n\x00"),
              "dashboard_many_lines": b"robotmode\n" * 20_000,
              "script_5MB_without_end": b"def f():\n" + b"x" * 5_000_000,
              "script_random_bytes": os.urandom(300_000),
              "script_endless_loop_without_sync": b"def f():\n  x = 0\n  while True:\n    x = x + 1\n  end\nend\n",
              "script_endless_recursion": b"def g(n):\n  return g(n + 1)\nend\ng(0)\n",
              "script_100000_nested_brackets": b"x = " + b"(" * 100_000 + b"1" + b")" * 100_000 + b"\n",
              "script_300000_element_list": b"x = [" + b"1, " * 300_000 + b"1]\n",
              "script_unknown_functions": b"def f():\n  socket_open(\"1.2.3.4\", 80)\n  movep(p[0,0,0,0,0,0])\nend\n",
              "script_moves_out_of_reach": b"movel(p[5, 5, 5, 0, 0, 0], a=1, v=1)\nmovej([9, 9, 9, 9, 9, 9])\n",
              "dashboard_load_outside_the_folder": b"load ../../../../etc/passwd\nload /dev/zero\nload /proc/self/mem\n"
              b"play\nload \x00\nload " + b"a" * 3000 + b"\n",
              "dashboard_program_commands_out_of_order": b"pause\nplay\nstop\nload\nget loaded program\n"
              b"programState\nisProgramSaved\nload rtde_control_loop.script\npause\nplay\nplay\npause\nstop\n" * 50}
    for name, data in frames.items():
        attacks[name] = _send_and_close(name.split("_")[0].replace("script", "script_0"), data)
    lines = {"control_not_json": b"{nope\n", "control_a_list": b"[1, 2]\n", "control_unknown": b'{"cmd": "x"}\n',
             "control_fault_nan_seconds": b'{"cmd": "fault", "name": "freeze_stream", "seconds": NaN}\n',
             "control_fault_text_seconds": b'{"cmd": "fault", "name": "freeze_stream", "seconds": "abc"}\n',
             "control_bad_face_pose": b'{"cmd": "set_part", "face_pose": [1, 2]}\n',
             "control_bad_board": b'{"cmd": "set_board", "board": {"cols": -1}}\n',
             "control_unterminated_1MB": b"{" * 1_000_000}
    for name, line in lines.items():
        attacks[name] = _control_line(line)
    return attacks


def run_ursim(attack: str) -> dict:
    """One attack on a fresh cyl-ursim, then a check that it still serves."""
    sim = URSimProcess()
    try:
        result = ursim_attacks()[attack](sim)
        result["problems"] += _still_serving(sim)
    finally:
        stderr = sim.close()
    result["problems"] += _traceback(stderr)
    return result


# ---- cyl-laser-sim -------------------------------------------------------------------------------------

LASER_SIM_ATTACKS = {  # name: (where, bytes)
    "control_unterminated_1MB": ("control", b"x" * 1_000_000), "control_binary": ("control", os.urandom(100_000)),
    "control_unknown_fault": ("control", b"fault melt\n"), "control_many_words": ("control", b"fault " * 600 + b"\n"),
    "pty_unterminated_1MB": ("pty", b"L" * 1_000_000), "pty_binary": ("pty", os.urandom(100_000)),
    "pty_many_commands": ("pty", b"LASER?\r\n" * 5000),
}


def run_laser_sim(attack: str) -> dict:
    """One attack on cyl-laser-sim's control port or its pty; then it must still answer on both."""
    proc = subprocess.Popen([str(BIN / "cyl-laser-sim"), "--max-runtime", "60"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    problems = []
    try:
        info = json.loads(proc.stdout.readline())
        where, data = LASER_SIM_ATTACKS[attack]
        if where == "control":
            with socket.create_connection(("127.0.0.1", info["control_port"]), timeout=5.0) as sock, \
                    contextlib.suppress(OSError):
                sock.sendall(data)
                sock.shutdown(socket.SHUT_WR)
                while sock.recv(65536):
                    pass
        else:
            fd = os.open(info["pty"], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            with contextlib.suppress(BlockingIOError):
                for k in range(0, len(data), 4096):
                    os.write(fd, data[k:k + 4096])
            os.close(fd)
        from cyl_locator.robot.laser import LaserError, LaserSwitch, SerialSettings  # noqa: PLC0415
        switch, errors = LaserSwitch(SerialSettings(port=info["pty"], timeout=1.0)), []
        for _ in range(3):  # answers to the attack may still be on the line: a client retries after an error
            time.sleep(0.5)
            try:
                switch.set(True)
                break
            except LaserError as err:
                errors.append(str(err)[:200])
        else:
            problems.append(f"the simulated laser stopped answering: {errors}")
        switch.close()
        with socket.create_connection(("127.0.0.1", info["control_port"]), timeout=5.0) as sock:
            sock.sendall(b"state\n")
            if "on" not in json.loads(sock.makefile().readline()):
                problems.append("the control port stopped answering")
    except (OSError, ValueError) as err:
        problems.append(f"{type(err).__name__}: {err}")
    finally:
        err = _terminate(proc)
    return {"problems": problems + _traceback(err)}


# ---- the laser's serial line -----------------------------------------------------------------------------

def _device(behaviour: str) -> Callable[[bytes], bytes | None]:
    """What a hostile laser controller answers to one command line (None: nothing)."""
    answers: dict[str, Callable[[bytes], bytes | None]] = {
        "correct": lambda c: {b"LASER ON": b"OK\r\n", b"LASER OFF": b"OK\r\n", b"LASER?": b"ON\r\n"}.get(c, b""),
        "silent": lambda c: None,
        "flood_no_line_end": lambda c: b"A" * 1_000_000,
        "flood_of_lines": lambda c: b"\r\n" * 100_000,
        "binary": lambda c: os.urandom(512) + b"\n",
        "nul_bytes": lambda c: b"\x00" * 64 + b"\r\n",
        "on_to_everything": lambda c: b"ON\r\n",
        "ok_to_everything": lambda c: b"OK\r\n",
        "echo": lambda c: c + b"\r\n",
        "error": lambda c: b"ERR overheated\r\n",
        "long_valid_looking": lambda c: b"O" * 200 + b"K\r\n",
        "half_line_then_silence": lambda c: b"O",
        "non_ascii": lambda c: "ÖK\r\n".encode(),
        "late_stale_lines": lambda c: b"OFF\r\nOK\r\nON\r\n",
    }
    return answers[behaviour]


def run_laser(behaviour: str) -> dict:
    """LaserSwitch.set(True) and query() against a device behaving so; LaserError or a true answer."""
    from cyl_locator.robot.laser import LaserError, LaserSwitch, SerialSettings  # noqa: PLC0415

    master, slave = pty.openpty()
    answer, stop = _device(behaviour), threading.Event()

    def serve() -> None:
        buffer = b""
        while not stop.is_set():
            if not select.select([master], [], [], 0.05)[0]:
                continue
            try:
                buffer += os.read(master, 1024)
            except OSError:
                return
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                reply = answer(line.strip())
                for k in range(0, len(reply or b""), 4096):
                    if stop.is_set():
                        return
                    with contextlib.suppress(OSError):
                        os.write(master, reply[k:k + 4096])

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    switch = LaserSwitch(SerialSettings(port=os.ttyname(slave), timeout=0.3))
    outcomes, start = [], time.monotonic()
    for action in (lambda: switch.set(True), switch.query):
        t0 = time.monotonic()
        try:
            outcomes.append({"result": action(), "seconds": round(time.monotonic() - t0, 3)})
        except LaserError as err:
            outcomes.append({"error": str(err)[:200], "seconds": round(time.monotonic() - t0, 3)})
    stop.set()
    switch.close()
    thread.join(timeout=2.0)
    os.close(master)
    os.close(slave)
    problems = [f"took {o['seconds']} s" for o in outcomes if o["seconds"] > 3.0]
    switched = "error" not in outcomes[0]
    if behaviour == "correct" and not (switched and outcomes[1].get("result") is True):
        problems.append("a correct device was not accepted")
    if behaviour != "correct" and switched:  # a query may read a state the device claims; a switch needs both
        problems.append("switching was confirmed by a device that never acknowledged it properly")
    return {"outcomes": outcomes, "seconds": round(time.monotonic() - start, 3), "problems": problems}


# ---- nodes -----------------------------------------------------------------------------------------------

def _table(node: str) -> tuple:
    import importlib  # noqa: PLC0415
    return importlib.import_module(f"cyl_locator.nodes.{node}").parameter_table()


DESIGN = ("-p", "use_design_calibration:=true")  # each set's own fault, not the missing calibration files
STARTUP = ("missing_params_file", "params_file_is_a_folder", "deep_params_file", "binary_params_file",
           "alias_bomb_params_file", "wrong_type_in_params_file", "double_as_text", "double_as_int",
           "double_out_of_range", "double_nan", "missing_value", "bad_remap", "missing_calibration",
           "files_source_empty_folder", "opencv_source_missing_device", "bag_source_missing_bag",
           "bag_source_not_a_bag", "bag_source_half_info_topics")


def _startup_sets(tmp: Path, node: str) -> dict[str, list[str]]:
    """Argument sets ``node`` must refuse at start-up with one line and exit 2 (files written to ``tmp``)."""
    double = next(p.name for p in _table(node) if isinstance(p.default, float) and p.high is not None)
    file_param = "handeye_file" if node == "grasp" else "calibration_file"
    deep = tmp / "deep.yaml"
    deep.write_text("a: " + "[" * 3000 + "]" * 3000)
    binary = tmp / "binary.yaml"
    binary.write_bytes(os.urandom(4096))
    bomb = tmp / "bomb.yaml"
    bomb.write_text("a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 9)}]\n" for k in range(8)))
    wrong_node = tmp / "wrong_types.yaml"
    wrong_node.write_text(f"/**:\n  ros__parameters:\n    {double}: fast\n")
    return {"missing_params_file": ["--params-file", str(tmp / "missing.yaml")],
            "params_file_is_a_folder": ["--params-file", str(tmp)],
            "deep_params_file": ["--params-file", str(deep)], "binary_params_file": ["--params-file", str(binary)],
            "alias_bomb_params_file": ["--params-file", str(bomb)],
            "wrong_type_in_params_file": ["--params-file", str(wrong_node)],
            "double_as_text": ["-p", f"{double}:=fast"], "double_as_int": ["-p", f"{double}:=1"],
            "double_out_of_range": ["-p", f"{double}:=1.0e9"], "double_nan": ["-p", f"{double}:=.nan"],
            "missing_value": ["-p", double], "bad_remap": ["-r", "::=x"],
            "missing_calibration": ["-p", f"{file_param}:=/nonexistent/file.yaml"],
            "files_source_empty_folder": ["-p", "source:=files", "-p", f"files_dir:={tmp}"],
            "opencv_source_missing_device": ["-p", "source:=opencv", "-p", "opencv.left_device:=/dev/no_camera"],
            "bag_source_missing_bag": ["-p", "source:=bag", "-p", f"bag_path:={tmp}/missing_bag"],
            "bag_source_not_a_bag": ["-p", "source:=bag", "-p", f"bag_path:={tmp}"],
            "bag_source_half_info_topics": ["-p", "source:=bag", "-p", f"bag_path:={tmp}", "-p",
                                            "bag_left_info_topic:=/stereo/left/camera_info"]}


def run_startup(node: str, name: str) -> dict:
    """The node started with one bad argument set: exit 2 within 30 s with one [FATAL] line."""
    import tempfile  # noqa: PLC0415
    with tempfile.TemporaryDirectory() as tmp:
        args = _startup_sets(Path(tmp), node)[name]
        try:
            proc = subprocess.run([str(BIN / node), "--ros-args", *DESIGN, *args], capture_output=True, text=True,
                                  timeout=30, env=_env(), check=False)
        except subprocess.TimeoutExpired:
            return {"problems": ["still running after 30 s"]}
    fatal = [line for line in proc.stderr.splitlines() if line.startswith("[FATAL]")]
    problems = _traceback(proc.stdout + proc.stderr)
    if proc.returncode != 2:
        problems.append(f"exit {proc.returncode}")
    if len(fatal) != 1:
        problems.append(f"{len(fatal)} [FATAL] lines")
    return {"exit": proc.returncode, "fatal": fatal[:2], "problems": problems}


class NodeProcess:
    """A node subprocess alone (nothing it talks to is running), and a client."""

    def __init__(self, node: str, *params: str) -> None:
        import tempfile  # noqa: PLC0415

        from cyl_locator.nodes.ros_client import RosClient  # noqa: PLC0415
        self.node = node
        self.log = tempfile.TemporaryFile()  # noqa: SIM115 (closed in close())
        extra = [*DESIGN, *(a for p in params for a in ("-p", p))]
        if node == "grasp":  # an address where no controller answers
            extra += ["-p", "robot_host:=127.0.0.254"]
        if node == "camera_driver":  # the simulated camera (a cell's default, opencv, has no device here)
            extra = ["-p", "source:=sim", *extra]
        self.proc = subprocess.Popen([str(BIN / node), "--ros-args", *extra], stdout=self.log,
                                     stderr=subprocess.STDOUT, env=_env())
        os.environ.update(_env())
        self.client = RosClient("fuzz_client")

    def close(self) -> tuple[int, str]:
        """Stop the node (SIGINT); its exit status and log."""
        self.client.close()
        self.proc.send_signal(2)
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.seek(0)
        return self.proc.returncode, self.log.read().decode(errors="replace")


def _bad_values(p: object, kind: str) -> list[object]:
    """Values parameter ``p`` must refuse, of one class."""
    default = p.default
    if kind == "types":
        if isinstance(default, bool):
            return ["yes", 1]
        if isinstance(default, int):
            return [1.5, "3"]
        if isinstance(default, float):
            return ["fast", True]
        if isinstance(default, str):
            return [3.0, False]
        return ["x", True]
    if kind == "ranges":
        out = []
        if p.low is not None:
            out.append(type(default)(p.low - abs(p.low) - 1))
        if p.high is not None:
            out.append(type(default)(p.high * 10 + 1))
        if p.choices:
            out += ["bogus", ""]
        if p.check is not None and isinstance(default, list):
            out += [[], [0.0] * 40]
        return out
    if kind == "non_finite" and (isinstance(default, float) or (isinstance(default, list) and default
                                                                 and isinstance(default[0], float))):
        if isinstance(default, float):
            return [math.nan, math.inf, -math.inf]
        return [[math.nan] * len(default), [math.inf] * len(default)]
    return []


def run_params(node: str, kind: str) -> dict:
    """Set every run-time parameter of ``node`` to values of one bad class: each refused, values unchanged."""
    from rcl_interfaces.srv import GetParameters  # noqa: PLC0415
    from rclpy.parameter import parameter_value_to_python  # noqa: PLC0415

    from cyl_locator.parameter_spec import Unset  # noqa: PLC0415
    table = _table(node)
    target = NodeProcess(node)
    name = f"/{node}"
    problems, sets = [], 0
    try:
        names = [p.name for p in table]
        before = target.client.call(GetParameters, f"{name}/get_parameters", GetParameters.Request(names=names),
                                    timeout=30.0).values
        if kind == "read_only":
            attempts = [(p.name, p.default) for p in table if p.read_only and not isinstance(p.default, Unset)]
            attempts += [("no_such_parameter", 1.0)]
        else:
            attempts = [(p.name, v) for p in table if not p.read_only for v in _bad_values(p, kind)]
        for pname, value in attempts:
            sets += 1
            (result,) = target.client.set_parameters(name, **{pname.replace(".", "__"): value})
            if result.successful:
                problems.append(f"{pname} := {value!r} accepted")
            elif not result.reason:
                problems.append(f"{pname} := {value!r} refused without a reason")
        after = target.client.call(GetParameters, f"{name}/get_parameters", GetParameters.Request(names=names),
                                   timeout=10.0).values
        changed = [n for n, a, b in zip(names, before, after, strict=True)
                   if parameter_value_to_python(a) != parameter_value_to_python(b)]
        if changed:
            problems.append(f"changed by refused sets: {changed}")
    except TimeoutError as err:
        problems.append(str(err))
    finally:
        code, log = target.close()
    problems += _traceback(log)
    if code not in (0, -2, 130):
        problems.append(f"the node ended with {code}")
    return {"sets": sets, "problems": problems}


SERVICES = {  # what: (node, extra parameters, service, type)
    "locator_measure_without_images": ("locator", ["measure_timeout_s:=1.0"], "/locator/measure", "Trigger"),
    "locator_measure_face_without_images": ("locator", ["measure_timeout_s:=1.0"], "/locator/measure_face",
                                            "Measure"),
    "recognizer_without_images": ("recognizer", ["recognize_timeout_s:=1.0"], "/recognizer/recognize", "Trigger"),
    "grasp_pick_without_controller": ("grasp", ["motion_enabled:=true"], "/grasp/pick", "Trigger"),
    "grasp_pick_part_without_controller": ("grasp", ["motion_enabled:=true"], "/grasp/pick_part", "Pick"),
    "grasp_recover_without_controller": ("grasp", ["motion_enabled:=true"], "/grasp/recover", "Trigger"),
    "grasp_measure_without_controller": ("grasp", ["motion_enabled:=true"], "/grasp/measure_in_base", "Trigger"),
    "grasp_pick_with_motion_disabled": ("grasp", [], "/grasp/pick", "Trigger"),
    "grasp_dry_run_without_locator": ("grasp", ["dry_run:=true"], "/grasp/pick", "Trigger"),
}


def run_service(what: str) -> dict:
    """Call a service whose sources are missing: a failure with a reason, in bounded time, the node alive."""
    from cyl_locator_interfaces.srv import Measure, Pick  # noqa: PLC0415
    from std_srvs.srv import Trigger  # noqa: PLC0415
    node, params, service, type_name = SERVICES[what]
    srv = {"Trigger": Trigger, "Measure": Measure, "Pick": Pick}[type_name]
    target = NodeProcess(node, *params)
    problems, reply = [], None
    try:
        t0 = time.monotonic()
        response = target.client.call(srv, service, srv.Request(), timeout=60.0)
        seconds = time.monotonic() - t0
        reason = response.message if type_name == "Trigger" else response.reason
        reply = {"success": response.success, "reason": reason[:300], "seconds": round(seconds, 2)}
        if response.success:
            problems.append("succeeded without its sources")
        elif not reason or (type_name == "Trigger" and not json.loads(reason).get("error")):
            problems.append(f"no reason given ({reason!r})")
        target.client.call(srv, service, srv.Request(), timeout=60.0)  # and it still answers
    except TimeoutError as err:
        problems.append(str(err))
    finally:
        code, log = target.close()
    if target.proc.returncode is not None and code not in (0, -2, 130):
        problems.append(f"the node ended with {code}")
    problems += _traceback(log)
    return {"reply": reply, "problems": problems}


def cases() -> list[list[str]]:
    """Every case as its arguments."""
    out = [["ursim", a] for a in ursim_attacks()]
    out += [["laser_sim", a] for a in LASER_SIM_ATTACKS]
    out += [["laser", b] for b in ("correct", "silent", "flood_no_line_end", "flood_of_lines", "binary", "nul_bytes",
                                   "on_to_everything", "ok_to_everything", "echo", "error", "long_valid_looking",
                                   "half_line_then_silence", "non_ascii", "late_stale_lines")]
    only = {"camera_driver": ("files_source_empty_folder", "opencv_source_missing_device", "bag_source_missing_bag",
                              "bag_source_not_a_bag", "bag_source_half_info_topics"),  # its own sources
            "locator": ("params_file_is_a_folder", "deep_params_file", "binary_params_file", "alias_bomb_params_file")}
    out += [["startup", n, s] for n in NODES for s in STARTUP
            if n == next((k for k, sets in only.items() if s in sets), n)]  # rcl parses files alike for every node
    out += [["params", n, k] for n in NODES for k in ("types", "ranges", "non_finite", "read_only")]
    out += [["service", w] for w in SERVICES]
    return out


def main(argv: list[str]) -> int:
    """Run one case (its JSON verdict on stdout; exit 1 when the target misbehaved), or list them."""
    if argv == ["--list"]:
        print("\n".join(" ".join(c) for c in cases()))
        return 0
    runners = {"ursim": run_ursim, "laser_sim": run_laser_sim, "laser": run_laser, "startup": run_startup,
               "params": run_params, "service": run_service}
    if not argv or argv[0] not in runners:
        print(json.dumps({"error": f"usage: fuzz_targets.py {{{'|'.join(runners)}}} ARGS... or --list"}))
        return 2
    result = {"target": argv, **runners[argv[0]](*argv[1:])}
    print(json.dumps(result, default=str))
    return 1 if result["problems"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

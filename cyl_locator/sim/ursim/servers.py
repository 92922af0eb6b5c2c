"""TCP servers of the simulated controller: RTDE (30004), dashboard (29999), script (30001-30003), control.

Every accepted socket gets TCP_NODELAY (the ur_rtde client loses its own on connect, and Nagle would
stall its small writes by ~40 ms). The clock thread advances the controller at 500 Hz; each started RTDE
connection streams its output recipe at the requested frequency.
"""

import contextlib
import json
import socket
import struct
import threading
import time
import traceback
from collections.abc import Callable, Iterator

from cyl_locator.sim.ursim.controller import Controller
from cyl_locator.sim.ursim.rtde_types import struct_format, type_of

HEADER = struct.Struct(">HB")
TICK_HZ = 500.0
MAX_LINE = 4096  # bytes of one dashboard or control line; a longer one closes the connection
MAX_SCRIPT = 1 << 20  # bytes of one script sent to 30001-30003; a longer one is dropped
WORLD_PERIOD_S = 0.05
DEFAULTS = {"VECTOR6D": [0.0] * 6, "VECTOR3D": [0.0] * 3, "VECTOR6INT32": [0] * 6, "VECTOR6UINT32": [0] * 6,
            "DOUBLE": 0.0}  # variables the simulation does not model


def _nodelay(conn: socket.socket) -> None:
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def _lines(conn: socket.socket) -> Iterator[str]:
    """The lines a client sends, until it closes or sends a line longer than MAX_LINE."""
    stream = conn.makefile("rb")
    while raw := stream.readline(MAX_LINE + 1):
        if len(raw) > MAX_LINE:
            return
        yield raw.decode(errors="replace")


def recv_exact(conn: socket.socket, size: int) -> bytes:
    """Exactly ``size`` bytes; ConnectionError when the peer closes first."""
    data = b""
    while len(data) < size:
        chunk = conn.recv(size - len(data))
        if not chunk:
            raise ConnectionError("closed")
        data += chunk
    return data


class Listener:
    """Accepts connections on one port and runs ``handler(conn)`` in a thread each."""

    def __init__(self, host: str, port: int, handler: Callable[[socket.socket], None], sim: "URSim",
                 faults_apply: bool = True) -> None:
        self.faults_apply = faults_apply  # the control channel itself is never refused or dropped
        self.sock = socket.create_server((host, port), reuse_port=False)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.handler = handler
        self.sim = sim
        self.thread = threading.Thread(target=self._accept, daemon=True, name=f"listen-{port}")
        self.thread.start()

    def _accept(self) -> None:
        while not self.sim.stopped.is_set():
            try:
                conn, _ = self.sock.accept()
            except (TimeoutError, OSError):
                continue
            if self.faults_apply and self.sim.controller.faults["refuse"]:
                conn.close()
                continue
            _nodelay(conn)
            if self.faults_apply:
                self.sim.track(conn)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        try:
            self.handler(conn)
        except (ConnectionError, OSError, struct.error):
            pass
        finally:
            self.sim.untrack(conn)
            with contextlib.suppress(OSError):
                conn.close()

    def close(self) -> None:
        """Stop accepting."""
        self.sock.close()


class URSim:
    """The whole simulator: controller, clock and servers; ``close`` stops everything."""

    def __init__(self, controller: Controller, host: str = "127.0.0.1", rtde_port: int = 30004,
                 dashboard_port: int = 29999, script_ports: tuple[int, ...] = (30001, 30002, 30003),
                 control_port: int = 0) -> None:
        self.controller = controller
        self.stopped = threading.Event()
        self._conns: set[socket.socket] = set()
        self._conns_lock = threading.Lock()
        self.listeners = {"rtde": Listener(host, rtde_port, self._rtde, self),
                          "dashboard": Listener(host, dashboard_port, self._dashboard, self),
                          "control": Listener(host, control_port, self._control, self, faults_apply=False)}
        for port in script_ports:
            self.listeners[f"script_{port}"] = Listener(host, port, self._script, self)
        self._clock = threading.Thread(target=self._run_clock, daemon=True, name="ursim-clock")
        self._clock.start()

    @property
    def ports(self) -> dict[str, int]:
        """The port of each server."""
        return {name: lst.port for name, lst in self.listeners.items()}

    def track(self, conn: socket.socket) -> None:
        """Remember an open connection (for the 'drop_connections' fault)."""
        with self._conns_lock:
            self._conns.add(conn)

    def untrack(self, conn: socket.socket) -> None:
        """Forget a closed connection."""
        with self._conns_lock:
            self._conns.discard(conn)

    def drop_connections(self) -> None:
        """Fault: cut every client connection."""
        with self._conns_lock:
            conns = list(self._conns)
        for conn in conns:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)

    def _run_clock(self) -> None:
        period = 1.0 / TICK_HZ
        last = written = time.monotonic()
        while not self.stopped.is_set():
            now = time.monotonic()
            self.controller.tick(min(now - last, 0.05))
            last = now
            if now - written >= WORLD_PERIOD_S:
                self.controller.write_world()
                written = now
            time.sleep(max(0.0, period - (time.monotonic() - now)))

    # ---- RTDE -------------------------------------------------------------------------------------------
    def _rtde(self, conn: socket.socket) -> None:
        c = self.controller
        inputs: dict[int, tuple[list[str], struct.Struct]] = {}
        output: dict = {}
        send_lock = threading.Lock()

        def send(kind: bytes, payload: bytes = b"") -> None:
            with send_lock:
                conn.sendall(HEADER.pack(len(payload) + 3, kind[0]) + payload)

        while not self.stopped.is_set():
            size, kind = HEADER.unpack(recv_exact(conn, 3))
            payload = recv_exact(conn, size - 3)
            kind = bytes([kind])
            if kind == b"V":
                send(b"V", b"\x01")
            elif kind == b"v":
                send(b"v", struct.pack(">IIII", *c.version))
            elif kind == b"O":
                frequency = struct.unpack(">d", payload[:8])[0]
                names = [n for n in payload[8:].decode(errors="replace").split(",") if n]
                types = [type_of(n, "output") or "NOT_FOUND" for n in names]
                if not 0.0 < frequency <= TICK_HZ:  # NaN too: the recipe is refused (id 0), nothing streams
                    output.clear()
                    send(b"O", b"\x00" + ",".join(types).encode())
                    continue
                output.update(names=names, types=types, frequency=frequency)
                output.pop("format", None)
                if "NOT_FOUND" not in types:
                    output["format"] = struct_format(types)
                send(b"O", b"\x01" + ",".join(types).encode())
            elif kind == b"I":
                names = [n for n in payload.decode(errors="replace").split(",") if n]
                types = [type_of(n, "input") or "NOT_FOUND" for n in names]
                recipe = len(inputs) + 1
                if "NOT_FOUND" not in types:
                    inputs[recipe] = (names, struct_format(types))
                send(b"I", bytes([recipe]) + ",".join(types).encode())
            elif kind == b"S":
                send(b"S", b"\x01")
                if "format" in output and not output.get("streaming"):
                    output["streaming"] = True
                    threading.Thread(target=self._stream, args=(conn, output, send), daemon=True).start()
            elif kind == b"P":
                output["streaming"] = False
                send(b"P", b"\x01")
            elif kind == b"U" and payload and payload[0] in inputs:
                names, fmt = inputs[payload[0]]
                values = fmt.unpack(payload[1:1 + fmt.size])
                c.apply_inputs(dict(zip(names, values, strict=True)))
            with contextlib.suppress(OSError):  # answer the client's next write at once (no delayed ACK)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)

    def _stream(self, conn: socket.socket, output: dict, send: Callable[[bytes, bytes], None]) -> None:
        period = 1.0 / output["frequency"]
        names, fmt = output["names"], output["format"]
        defaults = [DEFAULTS.get(t, 0) for t in output["types"]]
        generation = self.controller.drop_generation
        next_time = time.monotonic()
        try:
            while output.get("streaming") and not self.stopped.is_set():
                if time.monotonic() >= self.controller.faults["freeze_until"]:
                    values = self.controller.outputs()
                    flat = []
                    for n, default in zip(names, defaults, strict=True):
                        v = values.get(n, default)
                        flat.extend(v if isinstance(v, list) else [v])
                    send(b"U", b"\x01" + fmt.pack(*flat))
                if self.controller.drop_generation != generation:
                    return
                next_time += period
                time.sleep(max(0.0, next_time - time.monotonic()))
        except (OSError, struct.error):
            return

    # ---- dashboard and script ---------------------------------------------------------------------------
    def _dashboard(self, conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in _lines(conn):
            reply = self.controller.dashboard(line)
            if reply is None:
                conn.sendall(b"Disconnected\n")
                return
            conn.sendall(reply.encode() + b"\n")

    def _script(self, conn: socket.socket) -> None:
        buffer = b""
        conn.settimeout(0.05)
        while not self.stopped.is_set():
            try:
                chunk = conn.recv(65536)
            except TimeoutError:
                chunk = None
            if chunk == b"":
                break
            if chunk:
                buffer = buffer + chunk if len(buffer) + len(chunk) <= MAX_SCRIPT else b""
                continue
            if buffer.rstrip().endswith(b"end"):  # a complete program, and the sender paused
                if buffer.lstrip().startswith(b"def rtde_control():"):
                    self.controller.start_script()
                buffer = b""

    # ---- control channel (faults, world) ----------------------------------------------------------------
    def _control(self, conn: socket.socket) -> None:
        for line in _lines(conn):
            try:
                request = json.loads(line)
                reply = self.handle_control(request)
            except (ValueError, KeyError, TypeError) as err:
                reply = {"ok": False, "error": f"{type(err).__name__}: {err}"}
            except Exception as err:  # the control channel answers every request, and says why
                traceback.print_exc()
                reply = {"ok": False, "error": f"{type(err).__name__}: {err}"}
            conn.sendall((json.dumps(reply) + "\n").encode())

    def handle_control(self, request: dict) -> dict:
        """One control request: {"cmd": "state" | "fault" | "set_part" | "clear"} (see cyl-ursim --help)."""
        c = self.controller
        cmd = request["cmd"]
        if cmd == "state":
            return {"ok": True, **c.world()}
        if cmd == "set_part":
            c.set_part(request.get("name", "part"), request.get("face_pose"))
            return {"ok": True}
        if cmd == "set_board":
            c.set_board(request.get("board"))
            return {"ok": True}
        if cmd == "clear":
            c.clear_faults()
            return {"ok": True}
        if cmd == "fault":
            name = request["name"]
            if name == "protective_stop":
                c.protective_stop()
            elif name == "emergency_stop":
                c.emergency_stop()
            elif name == "program_stopped":
                c.stop_program("program stopped (fault injection)")
            elif name == "drop_connections":
                c.drop_generation += 1
                self.drop_connections()
            elif name == "freeze_stream":
                seconds = float(request.get("seconds", 5.0))
                if not 0.0 <= seconds <= 3600.0:
                    raise ValueError(f"freeze_stream seconds must be 0-3600, got {seconds}")
                c.faults["freeze_until"] = time.monotonic() + seconds
            elif name == "refuse_connections":
                c.faults["refuse"] = bool(request.get("on", True))
            else:
                raise ValueError(f"unknown fault {name!r}")
            return {"ok": True}
        raise ValueError(f"unknown control command {cmd!r}")

    def close(self) -> None:
        """Stop the clock and the servers, cut the connections."""
        self.stopped.set()
        for listener in self.listeners.values():
            listener.close()
        self.drop_connections()
        self._clock.join(timeout=2.0)

"""TCP servers of the simulated controller: RTDE (30004), dashboard (29999), script (30001-30003), control.

Every accepted socket gets TCP_NODELAY (the ur_rtde client loses its own on connect, and Nagle would
stall its small writes by ~40 ms). The clock thread advances the controller by one 2 ms tick per 2 ms of
wall time (catching up after a stall); each started RTDE connection sends its output recipe on the ticks
its frequency selects, never the same tick twice: under load packages are skipped, never repeated.

RTDE protocol versions 1 and 2 (the default before a client asks is 1, as on a real controller). An input
field one connection has claimed, or a fieldbus adapter holds, is ``IN_USE`` for every other connection
until the first one closes.
"""

import contextlib
import json
import math
import re
import select
import socket
import struct
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

from cyl_locator.sim.ursim.controller import Controller
from cyl_locator.sim.ursim.dashboard import Dashboard
from cyl_locator.sim.ursim.rtde_types import INPUTS, REGISTERS, struct_format, type_of
from cyl_locator.sim.ursim.telemetry import TICK_S
from cyl_locator.sim.ursim.urscript import MAX_SOURCE_BYTES, ScriptError, compile_program

HEADER = struct.Struct(">HB")
TICK_HZ = 1.0 / TICK_S
SNAPSHOTS = 16  # ticks of outputs kept: a stream finds its frequency's newest package time among them
MAX_CATCH_UP = 50  # ticks the clock makes up after a stall (100 ms); beyond, controller time falls behind
V1_FREQUENCY = 125.0  # protocol version 1 streams at a fixed 125 Hz
UR_RTDE_OFFSET = re.compile(r"reg_offset_int = # int register offset\s*(\d+)")
LOWER_RANGE = (*(f"input_{k}_register_{i}" for k in ("int", "double") for i in range(REGISTERS // 2)),
               "input_bit_registers0_to_31", "input_bit_registers32_to_63")
# the input fields an enabled adapter holds: EtherNet/IP (and, as users report, PROFINET) the lower registers and
# the I/O inputs (speed slider, digital and analog outputs); a MODBUS unit the lower registers (unverified;
# ur_rtde's own error names all three)
_IO_INPUTS = tuple(n for n in INPUTS if n != "external_force_torque")
FIELDBUS = {"ethernetip": (*LOWER_RANGE, *_IO_INPUTS), "profinet": (*LOWER_RANGE, *_IO_INPUTS), "modbus": LOWER_RANGE}
MAX_LINE = 4096  # bytes of one dashboard or control line; a longer one closes the connection
WORLD_PERIOD_TICKS = round(0.05 / TICK_S)  # the world (part, camera) is updated every 50 ms


def _nodelay(conn: socket.socket) -> None:
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def _lines(conn: socket.socket) -> Iterator[str]:
    """The lines a client sends, until it closes or sends a line longer than MAX_LINE."""
    stream = conn.makefile("rb")
    while raw := stream.readline(MAX_LINE + 1):
        if len(raw) > MAX_LINE:
            return
        yield raw.decode(errors="replace")


def _text_message(payload: bytes, v2: bool) -> str:
    """An RTDE text message from a client (v2: message, source and level; v1: level and message)."""
    if not v2:
        return payload[1:].decode(errors="replace")
    size = payload[0] if payload else 0
    message = payload[1:1 + size]
    source_size = payload[1 + size] if len(payload) > 1 + size else 0
    source = payload[2 + size:2 + size + source_size]
    return f"{source.decode(errors='replace')}: {message.decode(errors='replace')}"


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
                 control_port: int = 0, fieldbus: str | None = None, programs: Path | None = None) -> None:
        self.controller = controller
        self.dashboard = Dashboard(controller, programs)
        self.stopped = threading.Event()
        self.ticked = threading.Condition()
        self.streams = 0  # started output streams
        self.snapshots: deque[tuple[int, dict]] = deque(maxlen=SNAPSHOTS)
        self._conns: set[socket.socket] = set()
        self._rtde_conns: set[socket.socket] = set()
        controller.inputs_pending = self._inputs_pending
        self._conns_lock = threading.Lock()
        self._claims: dict[str, object] = dict.fromkeys(FIELDBUS[fieldbus], fieldbus) if fieldbus else {}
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
        due = time.monotonic()
        while not self.stopped.is_set():
            stall = self.controller.faults["stall_until"] - time.monotonic()
            if stall > 0:  # fault: the real-time loop overran
                time.sleep(min(stall, 0.1))
                continue
            late = int((time.monotonic() - due) / TICK_S) + 1
            for _ in range(min(late, MAX_CATCH_UP)):
                self.controller.tick()
                if self.controller.ticks % WORLD_PERIOD_TICKS == 0:
                    self.controller.write_world()
            if self.streams:  # the outputs of the newest tick (a catch-up's earlier ticks are skipped)
                self.snapshots.append((self.controller.ticks, self.controller.outputs()))
            due = due + late * TICK_S if late <= MAX_CATCH_UP else time.monotonic() + TICK_S
            with self.ticked:
                self.ticked.notify_all()
            time.sleep(max(0.0, due - time.monotonic()))

    # ---- RTDE -------------------------------------------------------------------------------------------
    def _claim(self, names: list[str], owner: object) -> list[bool]:
        """Claim input fields for ``owner``; per field whether it is in use by someone else."""
        with self._conns_lock:
            in_use = [self._claims.get(n, owner) is not owner for n in names]
            if not any(in_use):
                self._claims.update(dict.fromkeys(names, owner))
            return in_use

    def _release(self, owner: object) -> None:
        with self._conns_lock:
            self._claims = {n: o for n, o in self._claims.items() if o is not owner}

    def _rtde(self, conn: socket.socket) -> None:
        self._rtde_conns.add(conn)
        try:
            self._rtde_session(conn)
        finally:
            self._rtde_conns.discard(conn)
            self.controller.inputs_in_flight.discard(conn)
            self._release(conn)

    def _inputs_pending(self) -> bool:
        """Whether an RTDE connection has bytes nobody has read yet (queued while this process stalled)."""
        conns = [c for c in list(self._rtde_conns) if c.fileno() >= 0]
        try:
            readable, _, _ = select.select(conns, [], [], 0.0)
        except (OSError, ValueError):
            return False
        return bool(readable)

    def _rtde_session(self, conn: socket.socket) -> None:
        c = self.controller
        inputs: dict[int, tuple[list[str], struct.Struct]] = {}
        output: dict = {}
        session = {"protocol": 1, "next_input": 1}
        send_lock = threading.Lock()

        def send(kind: bytes, payload: bytes = b"") -> None:
            with send_lock:
                conn.sendall(HEADER.pack(len(payload) + 3, kind[0]) + payload)

        while not self.stopped.is_set():
            size, kind = HEADER.unpack(recv_exact(conn, 3))
            if kind == b"U"[0]:  # until it is applied, a watchdog waits for it
                c.inputs_in_flight.add(conn)
            try:
                payload = recv_exact(conn, max(0, size - 3))
                kind = bytes([kind])
                v2 = session["protocol"] == 2
                if kind == b"V":
                    requested = struct.unpack(">H", payload[:2])[0] if len(payload) >= 2 else 0
                    accepted = requested in (1, 2)
                    if accepted:
                        session["protocol"] = requested
                    send(b"V", bytes([accepted]))
                elif kind == b"v":
                    send(b"v", struct.pack(">IIII", *c.version))
                elif kind == b"O":
                    output["streaming"] = False  # a running stream ends; the new recipe gets its own
                    output = {}
                    frequency = struct.unpack(">d", payload[:8])[0] if v2 and len(payload) >= 8 else V1_FREQUENCY
                    names = [n for n in payload[8 if v2 else 0:].decode(errors="replace").split(",") if n]
                    types = [type_of(n, "output") or "NOT_FOUND" for n in names]
                    valid = bool(names) and "NOT_FOUND" not in types and 0.0 < frequency <= TICK_HZ  # NaN fails too
                    session["output_ok"] = valid
                    if valid:
                        output.update(names=names, types=types, frequency=frequency, format=struct_format(types),
                                      v2=v2)
                    send(b"O", (bytes([valid]) if v2 else b"") + ",".join(types).encode())
                elif kind == b"I":
                    names = [n for n in payload.decode(errors="replace").split(",") if n]
                    types = [type_of(n, "input") or "NOT_FOUND" for n in names]
                    if names and "NOT_FOUND" not in types:
                        claimed = self._claim(names, conn)
                        types = ["IN_USE" if used else t for t, used in zip(types, claimed, strict=True)]
                    recipe = 0
                    if names and "NOT_FOUND" not in types and "IN_USE" not in types:
                        recipe = session["next_input"] if v2 else 1
                        session["next_input"] += v2
                        inputs[recipe] = (names, struct_format(types))
                    send(b"I", (bytes([recipe]) if v2 else b"") + ",".join(types).encode())
                elif kind == b"S":
                    send(b"S", bytes([session.get("output_ok", True)]))
                    if "format" in output and not output.get("streaming"):
                        output["streaming"] = True
                        threading.Thread(target=self._stream, args=(output, send), daemon=True).start()
                elif kind == b"P":
                    output["streaming"] = False
                    send(b"P", b"\x01")
                elif kind == b"U":
                    recipe, body = (payload[0], payload[1:]) if v2 and payload else (1, payload)
                    if recipe in inputs and len(body) >= inputs[recipe][1].size:
                        names, fmt = inputs[recipe]
                        c.apply_inputs(dict(zip(names, fmt.unpack(body[:fmt.size]), strict=True)))
                elif kind == b"M":
                    c.log.append(f"RTDE message: {_text_message(payload, v2)}")
            finally:
                c.inputs_in_flight.discard(conn)
            with contextlib.suppress(OSError):  # answer the client's next write at once (no delayed ACK)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)

    def _stream(self, output: dict, send: Callable[[bytes, bytes], None]) -> None:
        """Send the output recipe on the ticks its frequency selects: the newest such tick not sent yet.

        A stream that runs late skips packages (each tick at most once, never an old one after a newer).
        """
        step = TICK_HZ / output["frequency"]
        names, fmt, prefix = output["names"], output["format"], b"\x01" if output["v2"] else b""
        c = self.controller
        generation = c.drop_generation
        anchor = sent = c.ticks

        def on_grid(tick: int) -> bool:  # a package time of this frequency falls in (tick - 1, tick]
            return math.floor((tick - anchor) / step) != math.floor((tick - 1 - anchor) / step)

        with self.ticked:
            self.streams += 1
        try:
            while output.get("streaming") and not self.stopped.is_set() and c.drop_generation == generation:
                with self.ticked:
                    self.ticked.wait(0.1)
                for tick, values in reversed(list(self.snapshots)):
                    if tick <= sent:
                        break
                    if on_grid(tick):
                        sent = tick
                        if time.monotonic() >= c.faults["freeze_until"]:
                            flat = []
                            for n in names:
                                v = values[n]
                                flat.extend(v if isinstance(v, list) else (v,))
                            send(b"U", prefix + fmt.pack(*flat))
                        break
        except (OSError, struct.error):
            return
        finally:
            with self.ticked:
                self.streams -= 1

    # ---- dashboard and script ---------------------------------------------------------------------------
    def _dashboard(self, conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in _lines(conn):
            reply = self.dashboard.reply(line)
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
            if chunk:
                # a longer script is dropped
                buffer = buffer + chunk if len(buffer) + len(chunk) <= MAX_SOURCE_BYTES else b""
                continue
            text = buffer.strip()
            if text and (chunk == b"" or not text.startswith((b"def ", b"sec ")) or text.endswith(b"end")):
                self.run_script(text.decode(errors="replace"))  # a complete program, and the sender paused
                buffer = b""
            if chunk == b"":
                break

    def run_script(self, text: str) -> None:
        """URScript sent to 30001-30003: ur_rtde's control script is emulated, anything else interpreted."""
        c = self.controller
        if text.startswith("def rtde_control():"):
            offset = UR_RTDE_OFFSET.search(text)  # ur_rtde writes its register offset into the script
            c.start_script(upper_range=offset is not None and int(offset.group(1)) > 0)
            return
        try:
            program = compile_program(text)
        except ScriptError as err:  # nothing runs; a real controller shows the error
            c.log.append(f"script rejected: {err}")
            return
        reason = c.run_program(program)
        if reason:
            c.log.append(f"script refused: {reason}")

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
            elif name == "stall_clock":
                seconds = float(request.get("seconds", 0.5))
                if not 0.0 <= seconds <= 10.0:
                    raise ValueError(f"stall_clock seconds must be 0-10, got {seconds}")
                c.faults["stall_until"] = time.monotonic() + seconds
            elif name == "refuse_connections":
                c.faults["refuse"] = bool(request.get("on", True))
            elif name == "slip":
                when = request.get("when", "now")
                if when not in ("now", "lift"):
                    raise ValueError(f"slip when must be now or lift, got {when!r}")
                c.slip(on_lift=when == "lift")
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

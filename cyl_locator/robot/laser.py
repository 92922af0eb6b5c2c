"""The cross laser's switch over a serial line (pyserial): an ASCII command protocol, or the RTS/DTR line.

Default ASCII protocol (every item a parameter): ``LASER ON`` / ``LASER OFF`` answered by ``OK``;
``LASER?`` answered by ``ON`` or ``OFF``; ``ERR <text>`` on a refused command; lines end in CR LF,
9600 baud 8N1. In ``rts`` / ``dtr`` mode a relay board follows the modem line (asserted = laser on) and
there is nothing to acknowledge. Every command checks its answer; no answer, a wrong answer or a
vanished port raise :class:`LaserError`, and the next command reopens the port and re-reads the state.
The port may be a device path or any pyserial URL (``rfc2217://host:port`` for a network serial server).
"""

import contextlib
import termios
import threading
import time
from dataclasses import dataclass

import serial

MODES = ("ascii", "rts", "dtr")
PARITIES = {"none": serial.PARITY_NONE, "even": serial.PARITY_EVEN, "odd": serial.PARITY_ODD}
PORT_ERRORS = (serial.SerialException, OSError, termios.error)  # a vanished pty raises termios.error
MAX_ANSWER = 256  # bytes; a longer answer line is garbage, not something to keep reading


class LaserError(RuntimeError):
    """The laser did not do or confirm what was asked; the message says what happened on which port."""


@dataclass(frozen=True)
class LaserProtocol:
    """Command strings and answers of the ASCII protocol (line ending added on sending)."""

    on: str = "LASER ON"
    off: str = "LASER OFF"
    query: str = "LASER?"
    ack: str = "OK"
    state_on: str = "ON"
    state_off: str = "OFF"
    line_ending: str = "\r\n"


@dataclass(frozen=True)
class SerialSettings:
    """Port and line settings; ``timeout`` (s) bounds every answer."""

    port: str
    baudrate: int = 9600
    parity: str = "none"
    bytesize: int = 8
    stopbits: float = 1
    timeout: float = 0.5
    mode: str = "ascii"


class LaserSwitch:
    """Thread-safe laser switch; ``state`` is the last confirmed state (None until known)."""

    def __init__(self, settings: SerialSettings, protocol: LaserProtocol | None = None) -> None:
        if settings.mode not in MODES:
            raise ValueError(f"laser mode must be one of {', '.join(MODES)}, got {settings.mode!r}")
        if settings.parity not in PARITIES:
            raise ValueError(f"parity must be one of {', '.join(PARITIES)}, got {settings.parity!r}")
        self.settings = settings
        self.protocol = protocol or LaserProtocol()
        self.state: bool | None = None
        self.on_since: float | None = None  # time.monotonic() when it was last switched on (None: off)
        self._port: serial.Serial | None = None
        self._lock = threading.Lock()

    def _open(self) -> serial.Serial:
        if self._port is None:
            s = self.settings
            try:
                port = serial.serial_for_url(s.port, baudrate=s.baudrate, parity=PARITIES[s.parity],
                                             bytesize=s.bytesize, stopbits=s.stopbits, timeout=s.timeout,
                                             write_timeout=s.timeout, do_not_open=True)
                if s.mode != "ascii":  # a port opens with both lines asserted: the relay's laser would flash on
                    port.rts = port.dtr = False
                port.open()
                self._port = port
            except (*PORT_ERRORS, ValueError) as err:
                raise LaserError(f"cannot open the laser's serial port {s.port}: {err}") from None
            if s.mode == "ascii":
                self.state = self._query_locked()  # after every (re)connect the state is read back
            else:
                self.state = None
        return self._port

    def _drop(self) -> None:
        if self._port is not None:
            with contextlib.suppress(*PORT_ERRORS):
                self._port.close()
        self._port = None
        self.state = None

    def _transact(self, command: str) -> str:
        """Send one command line, return the answer line (stripped)."""
        port = self._port
        name = self.settings.port
        try:
            port.reset_input_buffer()  # an answer belongs to its command: nothing stale or unsolicited before it
            port.write((command + self.protocol.line_ending).encode("ascii"))
            port.flush()
            deadline = time.monotonic() + self.settings.timeout
            raw = b""
            while not raw.endswith(b"\n") and len(raw) < MAX_ANSWER and time.monotonic() < deadline:
                raw += port.read_until(b"\n", size=MAX_ANSWER - len(raw))
        except PORT_ERRORS as err:
            self._drop()
            raise LaserError(f"laser serial port {name} lost: {err}") from None
        if not raw.endswith(b"\n"):
            self._drop()  # the next command starts on a clean line
            if len(raw) >= MAX_ANSWER:
                raise LaserError(f"the laser on {name} answered {command!r} with more than {MAX_ANSWER} bytes "
                                 f"and no line end: {raw[:40]!r}...")
            raise LaserError(f"no answer from the laser on {name} to {command!r} within "
                             f"{self.settings.timeout} s")
        text = raw.decode("ascii", errors="replace").strip()
        if text.startswith("ERR"):
            raise LaserError(f"the laser on {name} refused {command!r}: {text}")
        return text

    def _query_locked(self) -> bool:
        answer = self._transact(self.protocol.query)
        if answer == self.protocol.state_on:
            return True
        if answer == self.protocol.state_off:
            return False
        self._drop()
        raise LaserError(f"unexpected answer {answer!r} from the laser on {self.settings.port} to "
                         f"{self.protocol.query!r} (expected {self.protocol.state_on!r} or "
                         f"{self.protocol.state_off!r})")

    def query(self) -> bool:
        """Read the laser state back (ASCII mode), or the line level set last (RTS/DTR)."""
        with self._lock:
            self._open()
            if self.settings.mode != "ascii":
                try:
                    self.state = bool(self._port.rts if self.settings.mode == "rts" else self._port.dtr)
                except PORT_ERRORS as err:
                    self._drop()
                    raise LaserError(f"laser serial port {self.settings.port} lost: {err}") from None
                return self.state
            self.state = self._query_locked()
            return self.state

    def set(self, on: bool) -> None:
        """Switch the laser and confirm it (acknowledgement, then read-back); LaserError otherwise."""
        with self._lock:
            port = self._open()
            if self.settings.mode != "ascii":
                try:
                    if self.settings.mode == "rts":
                        port.rts = on
                    else:
                        port.dtr = on
                except PORT_ERRORS as err:
                    self._drop()
                    raise LaserError(f"laser serial port {self.settings.port} lost: {err}") from None
                self._switched(on)
                return
            command = self.protocol.on if on else self.protocol.off
            answer = self._transact(command)
            if answer != self.protocol.ack:
                self._drop()
                raise LaserError(f"unexpected answer {answer!r} from the laser on {self.settings.port} to "
                                 f"{command!r} (expected {self.protocol.ack!r})")
            state = self._query_locked()
            if state != on:
                raise LaserError(f"the laser on {self.settings.port} acknowledged {command!r} but reports "
                                 f"{'on' if state else 'off'}")
            self._switched(state)

    def _switched(self, on: bool) -> None:
        self.state = on
        if not on:
            self.on_since = None
        elif self.on_since is None:
            self.on_since = time.monotonic()

    def off_if_on_longer_than(self, max_on_s: float) -> bool:
        """Switch the laser off when it has been on longer than ``max_on_s`` (True if it did); LaserError."""
        since = self.on_since
        if since is None or time.monotonic() - since <= max_on_s:
            return False
        self.set(False)
        return True

    def close(self) -> None:
        """Close the port (the laser keeps its state)."""
        with self._lock:
            self._drop()

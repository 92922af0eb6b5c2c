"""Simulated laser controller on a pseudo-terminal, speaking the default ASCII protocol of robot.laser.

The client opens the pty's slave side (its path, or a symlink to it) with pyserial like a USB-serial
adapter. The laser state is also written to a JSON state file ``{"on": bool, "time": unix_s}`` that the
simulated camera reads, so stripes appear only while the laser is really on. Faults for tests:
``no_reply`` (commands ignored), ``garbage`` (nonsense answers), ``slow`` (answers after ``slow_s``),
``closed`` (the port vanishes; ``none`` afterwards opens a fresh pty at the same symlink).
"""

import contextlib
import json
import os
import select
import threading
import time
import tty
from pathlib import Path

from cyl_locator.robot.laser import LaserProtocol

FAULTS = ("none", "no_reply", "garbage", "slow", "closed")
MAX_LINE = 4096  # bytes kept of a command line still without its end


def read_state_file(path: str | Path) -> bool:
    """The laser state a controller simulator wrote (OSError / ValueError when missing or malformed)."""
    state = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(state, dict) or not isinstance(state.get("on"), bool):
        raise ValueError(f"{path}: not a laser state file (expected {{\"on\": true|false, ...}})")
    return state["on"]


class LaserControllerSim:
    """A thread serving one pty; ``port`` is the path a client opens (``link`` when given)."""

    def __init__(self, link: str | Path | None = None, state_file: str | Path | None = None,
                 protocol: LaserProtocol | None = None, slow_s: float = 2.0) -> None:
        self.protocol = protocol or LaserProtocol()
        self.link = Path(link) if link else None
        self.state_file = Path(state_file) if state_file else None
        self.slow_s = slow_s
        self.on = False
        self.fault = "none"
        self.commands: list[str] = []  # every command line received, for tests
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._master = self._slave = -1
        self.slave_path = ""
        self._open_pty()
        self._write_state()
        self._thread = threading.Thread(target=self._serve, name="laser-sim", daemon=True)
        self._thread.start()

    @property
    def port(self) -> str:
        """The path to open."""
        return str(self.link) if self.link else self.slave_path

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: a serial line
        self.slave_path = os.ttyname(self._slave)
        if self.link:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.slave_path)
            tmp.replace(self.link)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def _write_state(self) -> None:
        if self.state_file:
            tmp = self.state_file.with_name(self.state_file.name + ".tmp")
            tmp.write_text(json.dumps({"on": self.on, "time": time.time()}))
            tmp.replace(self.state_file)

    def set_fault(self, fault: str) -> None:
        """Inject a fault (or ``none`` to recover; after ``closed`` a new pty appears at the link)."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; one of {', '.join(FAULTS)}")
        with self._lock:
            if fault == "closed":
                self._close_pty()
            elif self.fault == "closed":
                self._open_pty()
            self.fault = fault

    def _answer(self, line: str) -> bytes | None:
        p = self.protocol
        self.commands.append(line)
        if self.fault == "no_reply":
            return None
        if self.fault == "garbage":
            return b"\x15?#!" + p.line_ending.encode()
        if self.fault == "slow":
            time.sleep(self.slow_s)
        if line in (p.on, p.off):
            self.on = line == p.on
            self._write_state()
            text = p.ack
        elif line == p.query:
            text = p.state_on if self.on else p.state_off
        else:
            text = f"ERR unknown command {line[:40]!r}"
        return (text + p.line_ending).encode()

    def _serve(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            with self._lock:
                master = self._master
            if master < 0:
                time.sleep(0.02)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(master, 1024)
            except OSError:
                time.sleep(0.02)  # the pty was closed under us (fault 'closed')
                continue
            buffer = (buffer + data)[-MAX_LINE:]  # a line longer than a real controller's buffer is garbage
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                reply = self._answer(raw.decode("ascii", errors="replace").strip())
                if reply is not None:
                    with contextlib.suppress(OSError):
                        os.write(master, reply)

    def close(self) -> None:
        """Stop serving and remove the pty (and the link)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
        if self.link:
            self.link.unlink(missing_ok=True)

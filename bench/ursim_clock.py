"""cyl-ursim's RTDE stream under CPU load: controller time on the 2 ms grid, skipped packages, CPU. ``make bench``.

One cyl-ursim process; one RTDE client (protocol 2) records ``timestamp`` and ``actual_q`` for 5 s at 125 and
500 Hz while 0, 1 or 2 other processes burn a core each (this machine has 2). Counted: timestamps that repeat
or go back (must be 0), steps off the frequency's grid (must be 0), the share of consecutive packages, the
largest gap, and the simulator's CPU. Writes bench/results/ursim_clock.md and ursim_clock.json (the rows under
``"runs"``).
"""

import json
import multiprocessing as mp
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cyl_locator.sim.ursim.servers import HEADER, TICK_HZ, TICK_S, recv_exact

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/ursim_clock.py", "cyl_locator/sim/ursim/", "cyl_locator/cli/ursim.py", "cyl_locator/robot/",
            "cyl_locator/sim/cell_truth.py")
BIN = Path(sys.executable).parent
RESULTS = Path(__file__).parent / "results"
SECONDS = 5.0
HOST = "127.0.0.201"


def _burn(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def _package(sock: socket.socket, kind: bytes) -> bytes:
    while True:
        size, got = HEADER.unpack(recv_exact(sock, 3))
        payload = recv_exact(sock, size - 3)
        if got == kind[0]:
            return payload


def _request(sock: socket.socket, kind: bytes, payload: bytes = b"") -> bytes:
    sock.sendall(HEADER.pack(len(payload) + 3, kind[0]) + payload)
    return _package(sock, kind)


def record(port: int, frequency: float) -> np.ndarray:
    """Timestamps of SECONDS of packages at ``frequency``."""
    with socket.create_connection((HOST, port), timeout=5.0) as sock:
        _request(sock, b"V", struct.pack(">H", 2))
        _request(sock, b"O", struct.pack(">d", frequency) + b"timestamp,actual_q")
        _request(sock, b"S")
        stamps, end = [], time.monotonic() + SECONDS
        while time.monotonic() < end:
            stamps.append(struct.unpack(">d", _package(sock, b"U")[1:9])[0])
    return np.array(stamps)


def cpu_seconds(pid: int) -> float:
    """User and system CPU seconds of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()  # after the command name
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    """Every load and frequency; the table."""
    prov = provenance.record(__file__, MEASURES)
    sim = subprocess.Popen([str(BIN / "cyl-ursim"), "--host", HOST, "--robot-mode", "running", "--max-runtime", "300"],
                           stdout=subprocess.PIPE, text=True)
    rows = []
    try:
        port = json.loads(sim.stdout.readline())["rtde"]
        for burners in (0, 1, 2):
            for frequency in (125.0, 500.0):
                load = [mp.get_context("spawn").Process(target=_burn, args=(SECONDS + 1.0,)) for _ in range(burners)]
                for proc in load:
                    proc.start()
                cpu, start = cpu_seconds(sim.pid), time.monotonic()
                stamps = record(port, frequency)
                cpu = (cpu_seconds(sim.pid) - cpu) / (time.monotonic() - start)
                for proc in load:
                    proc.join()
                ticks = np.diff(stamps) / TICK_S
                step = TICK_HZ / frequency
                rows.append({"burners": burners, "frequency_hz": frequency, "packages": len(stamps),
                             "repeated_or_back": int(np.sum(ticks <= 0)),
                             "off_grid": int(np.sum(~np.isclose(ticks / step, np.round(ticks / step), atol=1e-6))),
                             "consecutive": float(np.mean(np.isclose(ticks, step))),
                             "largest_gap_ms": float(ticks.max() * TICK_S * 1e3), "sim_cpu": cpu})
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    lines = ["# cyl-ursim's controller clock under load", "", *provenance.markdown(prov), "",
             f"`python bench/ursim_clock.py`: one RTDE client records {SECONDS:.0f} s of `timestamp` per frequency "
             "while 0-2 other processes burn a core each (2 cores here).", "",
             "| burning processes | Hz | packages | repeated or back | off the grid | consecutive | largest gap ms "
             "| simulator CPU (cores) |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['burners']} | {r['frequency_hz']:.0f} | {r['packages']} | {r['repeated_or_back']} | "
              f"{r['off_grid']} | {100 * r['consecutive']:.1f} % | {r['largest_gap_ms']:.0f} | {r['sim_cpu']:.2f} |"
              for r in rows]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "ursim_clock.md").write_text("\n".join(lines) + "\n")
    provenance.write_json(RESULTS / "ursim_clock.json", {"runs": rows, "provenance": prov})
    print("\n".join(lines))
    return 0 if all(r["repeated_or_back"] == 0 and r["off_grid"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

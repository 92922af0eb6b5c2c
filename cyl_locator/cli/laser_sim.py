"""cyl-laser-sim: a simulated laser controller on a pseudo-terminal, with fault injection."""

import argparse
import json
import signal
import socketserver
import sys
import threading
import time
from pathlib import Path

from cyl_locator.cli.arguments import JsonArgumentParser
from cyl_locator.sim.laser_controller import FAULTS, LaserControllerSim

MAX_LINE = 4096  # bytes of one control line (longer: refused, the connection closed)


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-laser-sim``."""
    parser = JsonArgumentParser(
        prog="cyl-laser-sim",
        description="Simulated cross-laser controller on a pseudo-terminal speaking the default ASCII protocol "
        "(LASER ON / LASER OFF -> OK, LASER? -> ON|OFF, CR LF). Prints one JSON line: the port to open, the "
        "control port and the state file. Control: connect to 127.0.0.1:<control_port> and send 'fault "
        f"<{'|'.join(FAULTS)}>' or 'state' lines.",
    )
    parser.add_argument("--link", type=Path, help="also make this symlink to the pty (a stable port name)")
    parser.add_argument("--state-file", type=Path,
                        help="write the laser state here as JSON (the simulated camera reads it)")
    parser.add_argument("--fault", choices=FAULTS, default="none", help="start with this fault injected")
    parser.add_argument("--slow", type=float, default=2.0, help="answer delay of the 'slow' fault (s)")
    parser.add_argument("--control-port", type=int, default=0,
                        help="TCP port on 127.0.0.1 for fault injection (0: any free port, printed)")
    parser.add_argument("--max-runtime", type=float, default=900.0,
                        help="exit by itself after this many seconds (default 900)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-laser-sim``."""
    args = build_parser().parse_args(argv)
    sim = LaserControllerSim(link=args.link, state_file=args.state_file, slow_s=args.slow)
    sim.set_fault(args.fault)

    class Control(socketserver.StreamRequestHandler):
        def handle(self) -> None:
            while raw := self.rfile.readline(MAX_LINE + 1):
                if len(raw) > MAX_LINE:
                    self.wfile.write(f"ERR line longer than {MAX_LINE} bytes\n".encode())
                    return
                words = raw.decode(errors="replace").split()
                if words[:1] == ["fault"] and len(words) == 2:
                    try:
                        sim.set_fault(words[1])
                        reply = "OK"
                    except ValueError as err:
                        reply = f"ERR {err}"
                elif words == ["state"]:
                    reply = json.dumps({"on": sim.on, "fault": sim.fault, "port": sim.port,
                                        "commands": len(sim.commands)})
                else:
                    reply = "ERR commands: 'fault <name>', 'state'"
                self.wfile.write((reply + "\n").encode())

    server = socketserver.ThreadingTCPServer(("127.0.0.1", args.control_port), Control)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    print(json.dumps({"port": sim.port, "pty": sim.slave_path, "control_port": server.server_address[1],
                      "state_file": str(args.state_file) if args.state_file else None}), flush=True)
    deadline = time.monotonic() + args.max_runtime
    while not stop.is_set() and time.monotonic() < deadline:
        stop.wait(0.2)
    server.shutdown()
    sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

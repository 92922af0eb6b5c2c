"""A one-shot RTDE reader for output fields ur_rtde's receive interface has no getter for (tool analog inputs).

UR's RTDE protocol version 2 on port 30004: ask for the protocol, set up an output recipe of the named
fields, start, take the first data package, close. Every socket operation is bounded by ``timeout``;
a failure is an OSError saying what went wrong.
"""

import socket
import struct

RTDE_PORT = 30004
PROTOCOL_VERSION = 2
REQUEST_PROTOCOL_VERSION, SETUP_OUTPUTS, START, DATA_PACKAGE = ord("V"), ord("O"), ord("S"), ord("U")
FORMATS = {"DOUBLE": ("d", 1), "UINT64": ("Q", 1), "UINT32": ("I", 1), "INT32": ("i", 1), "UINT8": ("B", 1),
           "BOOL": ("?", 1), "VECTOR6D": ("d", 6), "VECTOR3D": ("d", 3), "VECTOR6INT32": ("i", 6),
           "VECTOR6UINT32": ("I", 6)}  # RTDE type -> (struct code, count)
FREQUENCY_HZ = 125.0


def _send(sock: socket.socket, kind: int, payload: bytes = b"") -> None:
    sock.sendall(struct.pack(">HB", 3 + len(payload), kind) + payload)


def _receive(stream, kind: int) -> bytes:
    """The payload of the next package of ``kind`` (others, such as text messages, are skipped)."""
    while True:
        header = stream.read(3)
        if len(header) < 3:
            raise OSError("the RTDE server closed the connection")
        size, got = struct.unpack(">HB", header)
        payload = stream.read(size - 3)
        if len(payload) < size - 3:
            raise OSError("the RTDE server closed the connection")
        if got == kind:
            return payload


def read_outputs(host: str, names: tuple[str, ...], timeout: float, port: int = RTDE_PORT) -> dict[str, object]:
    """One sample of the RTDE output fields ``names`` (field name -> value)."""
    with socket.create_connection((host, port), timeout=timeout) as sock, sock.makefile("rb") as stream:
        _send(sock, REQUEST_PROTOCOL_VERSION, struct.pack(">H", PROTOCOL_VERSION))
        if not _receive(stream, REQUEST_PROTOCOL_VERSION)[0]:
            raise OSError(f"the RTDE server at {host} refused protocol version {PROTOCOL_VERSION}")
        _send(sock, SETUP_OUTPUTS, struct.pack(">d", FREQUENCY_HZ) + ",".join(names).encode())
        reply = _receive(stream, SETUP_OUTPUTS)
        types = reply[1:].decode().split(",")
        if any(t not in FORMATS for t in types):
            raise OSError(f"the RTDE server at {host} cannot send {', '.join(names)} (types {', '.join(types)})")
        _send(sock, START)
        if not _receive(stream, START)[0]:
            raise OSError(f"the RTDE server at {host} refused to start the output stream")
        data = _receive(stream, DATA_PACKAGE)
        values = struct.unpack(">" + "".join(f"{FORMATS[t][1]}{FORMATS[t][0]}" for t in types), data[1:])
    out, k = {}, 0
    for name, kind in zip(names, types, strict=True):
        count = FORMATS[kind][1]
        out[name] = values[k] if count == 1 else list(values[k:k + count])
        k += count
    return out

"""Point-cloud files: PCD (DATA ascii, binary, binary_compressed) and PLY (ascii, binary little / big endian).

Pure numpy, no ROS and no point-cloud library. Points are metres in the file's own frame (for clouds saved by a
sensor driver, the sensor frame; a PCD VIEWPOINT gives the sensor pose in that frame). Colours are 8-bit RGB.
PCD's binary_compressed data is LZF (liblzf's format), implemented here by :func:`lzf_compress` and
:func:`lzf_decompress`.
"""

import io
import struct
from bisect import bisect_left
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

_IDENTITY_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


class CloudFormatError(ValueError):
    """A point-cloud file that cannot be read or written as its format says; the message names the file."""


class _ContentError(Exception):
    """What is wrong with a file's content; the public functions prefix the file name."""


@dataclass(eq=False)
class Cloud:
    """Points in metres (N, 3) with optional per-point unit normals (N, 3) and RGB colours (N, 3) uint8.

    An organized cloud (``height > 1``) keeps the sensor's ``width x height`` grid row by row and holds NaN rows
    where the sensor saw nothing; ``width`` and ``height`` are None for an unorganized cloud. ``viewpoint`` is
    the PCD sensor pose in the cloud's frame: translation (m) then unit quaternion, ``tx ty tz qw qx qy qz``.
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    width: int | None = None
    height: int | None = None
    viewpoint: np.ndarray = field(default_factory=lambda: np.array(_IDENTITY_VIEWPOINT))

    def __post_init__(self) -> None:
        self.points = _rows(self.points, np.float64, "points")
        n = len(self.points)
        if self.normals is not None:
            self.normals = _rows(self.normals, np.float64, "normals", n)
        if self.colors is not None:
            colors = np.asarray(self.colors)
            if colors.dtype != np.uint8 and (
                colors.dtype.kind not in "iu" or (colors.size and (colors.min() < 0 or colors.max() > 255))
            ):
                raise ValueError("colors must be integers in 0..255")
            self.colors = _rows(colors, np.uint8, "colors", n)
        if (self.width is None) != (self.height is None):
            raise ValueError("width and height must be given together")
        if self.width is not None:
            self.width, self.height = int(self.width), int(self.height)
            if self.width * self.height != n:
                raise ValueError(f"width {self.width} x height {self.height} != {n} points")
        self.viewpoint = np.asarray(self.viewpoint, dtype=np.float64)
        if self.viewpoint.shape != (7,):
            raise ValueError(f"viewpoint must hold 7 values (tx ty tz qw qx qy qz), got shape {self.viewpoint.shape}")

    def __len__(self) -> int:
        return len(self.points)

    def finite(self) -> "Cloud":
        """The rows whose x, y and z are all finite (unorganized)."""
        return self.select(np.isfinite(self.points).all(axis=1))

    def select(self, index: np.ndarray) -> "Cloud":
        """The rows picked by an integer index array or a boolean mask (unorganized, same viewpoint)."""
        index = np.asarray(index)
        return Cloud(
            self.points[index],
            None if self.normals is None else self.normals[index],
            None if self.colors is None else self.colors[index],
            viewpoint=self.viewpoint.copy(),
        )


def _rows(values: np.ndarray, dtype: type, what: str, n: int | None = None) -> np.ndarray:
    """``values`` as an (n, 3) array of ``dtype``."""
    array = np.asarray(values, dtype=dtype)
    if array.size == 0:
        array = array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3 or (n is not None and len(array) != n):
        raise ValueError(f"{what} must be ({'N' if n is None else n}, 3), got shape {array.shape}")
    return array


# ---------------------------------------------------------------------------------------------------------- LZF

_MAX_LITERAL = 32  # liblzf: control byte < 32 is a literal run of ctrl + 1 bytes
_MAX_OFFSET = 8192  # a back-reference reaches at most 8192 bytes back (13-bit offset + 1)
_MAX_MATCH = 264  # a back-reference copies 3 .. 2 + 7 + 255 bytes


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decode an LZF (liblzf) stream whose decoded length is exactly ``size`` bytes; ValueError if corrupt."""
    src = bytes(data)
    n = len(src)
    out = bytearray()
    i = 0
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < _MAX_LITERAL:
            end = i + ctrl + 1
            if end > n:
                raise ValueError(f"LZF literal run at byte {i - 1} runs past the end of the data")
            out += src[i:end]
            i = end
        else:
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    raise ValueError("LZF stream ends inside a back-reference")
                length += src[i]
                i += 1
            if i >= n:
                raise ValueError("LZF stream ends inside a back-reference")
            distance = ((ctrl & 0x1F) << 8 | src[i]) + 1
            i += 1
            length += 2
            start = len(out) - distance
            if start < 0:
                raise ValueError(f"LZF back-reference at byte {i - 2} points before the start of the data")
            if distance >= length:
                out += out[start : start + length]
            else:  # overlapping copy: the last `distance` bytes repeat
                out += (out[start:] * (length // distance + 1))[:length]
        if len(out) > size:
            raise ValueError(f"LZF data decodes to more than the {size} bytes declared")
    if len(out) != size:
        raise ValueError(f"LZF data decodes to {len(out)} bytes, {size} declared")
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """Encode bytes as an LZF (liblzf) stream, decodable by liblzf's ``lzf_decompress`` and PCL.

    Greedy like liblzf: at each position the most recent earlier occurrence of the next three bytes within 8 KiB
    (liblzf's hash table, here exact and built with numpy) starts a back-reference, extended as far as it
    matches (up to 264 bytes); bytes without one go out as literal runs of up to 32.
    """
    src = bytes(data)
    n = len(src)
    out = bytearray()
    literal_start = 0
    if n >= 3:
        a = np.frombuffer(src, np.uint8).astype(np.int32)
        key = a[:-2] << 16 | a[1:-1] << 8 | a[2:]
        order = np.argsort(key, kind="stable")
        same = key[order[1:]] == key[order[:-1]]
        previous = np.full(n - 2, -1, dtype=np.int64)
        previous[order[1:][same]] = order[:-1][same]
        positions = np.arange(n - 2)
        usable = (previous >= 0) & (positions - previous <= _MAX_OFFSET)
        candidates = np.flatnonzero(usable).tolist()
        references = previous[usable].tolist()
        k = 0
        while k < len(candidates):
            p, ref = candidates[k], references[k]
            longest = min(_MAX_MATCH, n - p)
            length = longest
            if src[p : p + longest] != src[ref : ref + longest]:
                length = 3  # the first three bytes match by construction
                while src[p + length] == src[ref + length]:
                    length += 1
            _literals(out, src, literal_start, p)
            offset = p - ref - 1
            if length < 9:
                out += bytes(((length - 2) << 5 | offset >> 8, offset & 0xFF))
            else:
                out += bytes((0xE0 | offset >> 8, length - 9, offset & 0xFF))
            literal_start = p + length
            k = bisect_left(candidates, literal_start, k + 1)
    _literals(out, src, literal_start, n)
    return bytes(out)


def _literals(out: bytearray, src: bytes, start: int, end: int) -> None:
    """Append ``src[start:end]`` as LZF literal runs."""
    for i in range(start, end, _MAX_LITERAL):
        chunk = src[i : min(i + _MAX_LITERAL, end)]
        out.append(len(chunk) - 1)
        out += chunk


# ------------------------------------------------------------------------------------------------- shared helpers

_XYZ = ("x", "y", "z")
_PLURAL = {"point": "points", "vertex": "vertices"}


def _header_lines(raw: bytes, last: str) -> tuple[list[str], int]:
    """The non-empty header lines up to and including the one starting with ``last``, and the data's offset."""
    lines = []
    pos = 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise _ContentError(f"header line at byte {pos} is not ASCII text") from None
        pos = end + 1
        if line:
            lines.append(line)
            if line.split()[0].lower() == last.lower():
                return lines, min(pos, len(raw))
    raise _ContentError(f"header has no {last} line")


def _int(text: str, what: str) -> int:
    """A non-negative integer from the header."""
    try:
        value = int(text)
    except ValueError:
        raise _ContentError(f"{what} must be an integer, got {text!r}") from None
    if value < 0:
        raise _ContentError(f"{what} must not be negative, got {value}")
    return value


def _text_rows(raw: bytes, start: int, skip: int, n: int, k: int, what: str) -> np.ndarray:
    """The (n, k) string tokens of ascii data lines ``skip .. skip + n`` after byte ``start``."""
    try:
        text = raw[start:].decode("ascii")
    except UnicodeDecodeError:
        raise _ContentError("ascii data is not ASCII text") from None
    lines = [line for line in text.splitlines() if line.strip()][skip : skip + n]
    if len(lines) < n:
        raise _ContentError(f"data shorter than the header says: {n} {_PLURAL[what]} declared, {len(lines)} data lines")
    rows = [line.split() for line in lines]
    for i, row in enumerate(rows):
        if len(row) != k:
            raise _ContentError(f"{what} {i} has {len(row)} values, expected {k}")
    return np.array(rows, dtype=str).reshape(n, k)


def _parse_tokens(tokens: np.ndarray, dtype: np.dtype, name: str) -> np.ndarray:
    """Text tokens of one field as ``dtype`` (integer fields range-checked), as the binary data would hold them."""
    try:
        if dtype.kind == "f":
            with np.errstate(over="ignore"):  # out of float32 range: inf, as a binary file would hold it
                return tokens.astype(dtype)
        values = tokens.astype(np.int64)
    except (ValueError, OverflowError):
        raise _ContentError(f"field {name!r} holds a value that is not a {dtype.name} number") from None
    limits = np.iinfo(dtype)
    if values.size and (values.min() < limits.min or values.max() > limits.max):
        raise _ContentError(f"field {name!r} holds a value outside the range of {dtype.name}")
    return values.astype(dtype)


def _binary_columns(
    raw: bytes, start: int, n: int, layout: list[tuple[str, np.dtype, int]], wanted: set[str], what: str
) -> dict[str, np.ndarray]:
    """The wanted fields (first value of each) of ``n`` packed records ``(name, dtype, count)`` after ``start``."""
    step = sum(dtype.itemsize * count for _, dtype, count in layout)
    need = n * step
    if len(raw) - start < need:
        raise _ContentError(
            f"binary data shorter than the header says: {n} {_PLURAL[what]} x {step} bytes = {need} bytes, "
            f"file holds {max(len(raw) - start, 0)}"
        )
    rows = np.frombuffer(memoryview(raw)[start : start + need], np.uint8).reshape(n, step)
    columns: dict[str, np.ndarray] = {}
    offset = 0
    for name, dtype, count in layout:
        if name in wanted and name not in columns:
            columns[name] = np.ascontiguousarray(rows[:, offset : offset + dtype.itemsize]).view(dtype)[:, 0]
        offset += dtype.itemsize * count
    return columns


def _points_normals(
    columns: dict[str, np.ndarray], normals: tuple[str, ...], what: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3) float64 points and normals (None unless all three normal ``what`` are present)."""
    if not set(_XYZ) <= columns.keys():
        raise _ContentError(f"no x, y, z {what}")
    with np.errstate(invalid="ignore"):  # signalling-NaN bit patterns stay NaN
        points = np.column_stack([columns[a].astype(np.float64) for a in _XYZ])
        if not set(normals) <= columns.keys():
            return points, None
        return points, np.column_stack([columns[a].astype(np.float64) for a in normals])


def _channels(columns: dict[str, np.ndarray], names: tuple[str, ...], what: str) -> np.ndarray | None:
    """(N, 3) uint8 colours from three 8-bit unsigned fields, None unless all three are present."""
    if not set(names) <= columns.keys():
        return None
    for name in names:
        if columns[name].dtype != np.uint8:
            raise _ContentError(f"colour {what} {name!r} must be 8-bit unsigned, got {columns[name].dtype.name}")
    return np.column_stack([columns[a] for a in names])


def _ascii_table(columns: list[np.ndarray], integer: list[bool]) -> bytes:
    """One text line per row: float32-exact ``%.9g`` for float columns, ``%d`` for integer ones."""
    exact = [c if i else c.astype(np.float32).astype(np.float64) for c, i in zip(columns, integer, strict=True)]
    table = np.column_stack(exact)
    buffer = io.StringIO()
    np.savetxt(buffer, table, fmt=["%d" if i else "%.9g" for i in integer])
    return buffer.getvalue().encode("ascii")


def _records(columns: list[tuple[str, str, np.ndarray]]) -> np.ndarray:
    """A structured array with one field ``(name, dtype)`` per column."""
    records = np.empty(len(columns[0][2]), dtype=[(name, dtype) for name, dtype, _ in columns])
    for name, _, values in columns:
        records[name] = values
    return records


def _guard(path: Path, action, *args):
    """Run ``action(*args)``, turning a content problem into a CloudFormatError naming ``path``."""
    try:
        return action(*args)
    except _ContentError as problem:
        raise CloudFormatError(f"{path}: {problem}") from None


# ---------------------------------------------------------------------------------------------------------- PCD

_PCD_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("I", 1): "i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
    ("U", 1): "u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
}
_PCD_KEYWORDS = {"VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS"}
_PCD_DATA = ("ascii", "binary", "binary_compressed")
_PCD_NORMALS = ("normal_x", "normal_y", "normal_z")
_PCD_PACKED = ("rgb", "rgba")  # packed 0x??RRGGBB in 4 bytes (PCL stores rgb as F 4 with the integer's bits)
_PCD_CHANNELS = ("r", "g", "b")
_PCD_WANTED = {*_XYZ, *_PCD_NORMALS, *_PCD_PACKED, *_PCD_CHANNELS}


class _PcdField(NamedTuple):
    name: str
    dtype: np.dtype  # little-endian storage type of one value
    count: int


class _PcdHeader(NamedTuple):
    fields: list[_PcdField]
    width: int
    height: int
    viewpoint: np.ndarray
    points: int
    data: str  # "ascii", "binary" or "binary_compressed"
    start: int  # byte offset of the data


def read_pcd(path: str | Path) -> Cloud:
    """Read a PCD file (VERSION 0.5 .. 0.7, DATA ascii, binary or binary_compressed)."""
    path = Path(path)
    return _guard(path, _parse_pcd, path.read_bytes())


def _parse_pcd(raw: bytes) -> Cloud:
    if not raw:
        raise _ContentError("empty file")
    header = _pcd_header(raw)
    n = header.points
    if header.data == "ascii":
        columns = _pcd_ascii_columns(raw, header)
    elif header.data == "binary":
        layout = [(f.name, f.dtype, f.count) for f in header.fields]
        columns = _binary_columns(raw, header.start, n, layout, _PCD_WANTED, "point")
    else:
        columns = _pcd_compressed_columns(raw, header)
    points, normals = _points_normals(columns, _PCD_NORMALS, "fields")
    packed = [name for name in _PCD_PACKED if name in columns]
    colors = _unpack_colours(columns[packed[0]], packed[0]) if packed else _channels(columns, _PCD_CHANNELS, "field")
    organized = header.height > 1
    return Cloud(
        points,
        normals,
        colors,
        header.width if organized else None,
        header.height if organized else None,
        header.viewpoint,
    )


def _unpack_colours(column: np.ndarray, name: str) -> np.ndarray:
    """(N, 3) uint8 RGB from a 4-byte field holding 0x??RRGGBB (float fields: the integer's bits)."""
    if column.dtype.itemsize != 4:
        raise _ContentError(f"packed colour field {name!r} must be 4 bytes, got {column.dtype.itemsize}")
    packed = np.ascontiguousarray(column).view("<u4")
    return np.column_stack([(packed >> shift) & 0xFF for shift in (16, 8, 0)]).astype(np.uint8)


def _pcd_header(raw: bytes) -> _PcdHeader:
    values: dict[str, list[str]] = {}
    lines, start = _header_lines(raw, "DATA")
    for line in lines:
        keyword, *rest = line.split()
        keyword = keyword.upper()
        if keyword.startswith("#"):
            continue
        if keyword != "DATA" and keyword not in _PCD_KEYWORDS:
            raise _ContentError(f"unknown header line {line[:60]!r}")
        values["FIELDS" if keyword == "COLUMNS" else keyword] = rest
    names = values.get("FIELDS")
    if not names:
        raise _ContentError("header names no FIELDS")
    k = len(names)
    # PCD 0.5 files may lack SIZE, TYPE and COUNT: PCL then assumes F 4, count 1
    sizes = [_int(s, "SIZE") for s in values.get("SIZE", ["4"] * k)]
    types = values.get("TYPE", ["F"] * k)
    counts = [_int(c, "COUNT") for c in values.get("COUNT", ["1"] * k)]
    for keyword, given in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(given) != k:
            raise _ContentError(f"{keyword} has {len(given)} values but FIELDS names {k} fields")
    fields = []
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        dtype = _PCD_TYPES.get((kind.upper(), size))
        if dtype is None:
            raise _ContentError(f"field {name!r} has unsupported SIZE {size} / TYPE {kind}")
        if count < 1 or (name in _PCD_WANTED and count != 1):
            raise _ContentError(f"field {name!r} has COUNT {count}, expected {1 if name in _PCD_WANTED else '>= 1'}")
        fields.append(_PcdField(name, np.dtype(dtype), count))
    if "POINTS" not in values:
        raise _ContentError("header has no POINTS line")
    n = _int(" ".join(values["POINTS"]), "POINTS")
    width = _int(" ".join(values["WIDTH"]), "WIDTH") if "WIDTH" in values else None
    height = _int(" ".join(values["HEIGHT"]), "HEIGHT") if "HEIGHT" in values else None
    if height is None:  # older files: unorganized
        width, height = (n if width is None else width), 1
    elif width is None:
        raise _ContentError("HEIGHT given without WIDTH")
    if width * height != n:
        raise _ContentError(f"WIDTH {width} x HEIGHT {height} != POINTS {n}")
    viewpoint = values.get("VIEWPOINT", [str(v) for v in _IDENTITY_VIEWPOINT])
    try:
        viewpoint = np.array([float(v) for v in viewpoint])
    except ValueError:
        raise _ContentError(f"VIEWPOINT must hold numbers, got {' '.join(viewpoint)!r}") from None
    if viewpoint.shape != (7,):
        raise _ContentError(f"VIEWPOINT must hold 7 values (tx ty tz qw qx qy qz), got {len(viewpoint)}")
    data = " ".join(values["DATA"]).lower()
    if data not in _PCD_DATA:
        raise _ContentError(f"unknown DATA kind {data!r} (expected ascii, binary or binary_compressed)")
    return _PcdHeader(fields, width, height, viewpoint, n, data, start)


def _pcd_ascii_columns(raw: bytes, header: _PcdHeader) -> dict[str, np.ndarray]:
    total = sum(f.count for f in header.fields)
    table = _text_rows(raw, header.start, 0, header.points, total, "point")
    columns: dict[str, np.ndarray] = {}
    index = 0
    for f in header.fields:
        if f.name in _PCD_WANTED and f.name not in columns:
            tokens = table[:, index]
            packed = f.name in _PCD_PACKED and f.dtype.itemsize == 4
            columns[f.name] = _packed_tokens(tokens, f.name) if packed else _parse_tokens(tokens, f.dtype, f.name)
        index += f.count
    return columns


def _packed_tokens(tokens: np.ndarray, name: str) -> np.ndarray:
    """Packed colours as uint32: an integer token is the value (newer PCL), any other the float's bits (older PCL)."""
    integer = np.char.isdigit(tokens)
    packed = np.empty(len(tokens), dtype=np.uint32)
    try:
        values = tokens[integer].astype(np.uint64)
        packed[~integer] = tokens[~integer].astype(np.float32).view(np.uint32)
    except (ValueError, OverflowError):
        raise _ContentError(f"field {name!r} holds a value that is neither an integer nor a float") from None
    if values.size and values.max() > 0xFFFFFFFF:
        raise _ContentError(f"field {name!r} holds a packed colour above 2^32 - 1")
    packed[integer] = values
    return packed


def _pcd_compressed_columns(raw: bytes, header: _PcdHeader) -> dict[str, np.ndarray]:
    """Fields of LZF data laid out field by field (all x, then all y, ...); PCL leaves `_` padding out."""
    n = header.points
    body = raw[header.start :]
    if len(body) < 8:
        raise _ContentError(f"binary_compressed data holds {len(body)} bytes, too few for its two size words")
    compressed, uncompressed = struct.unpack_from("<II", body)
    if len(body) - 8 < compressed:
        raise _ContentError(
            f"binary_compressed data shorter than declared: {compressed} bytes, {len(body) - 8} present"
        )
    fields = [f for f in header.fields if f.name != "_"]
    expected = n * sum(f.dtype.itemsize * f.count for f in fields)
    if uncompressed != expected:
        raise _ContentError(f"binary_compressed uncompressed size {uncompressed} != {expected} bytes for POINTS {n}")
    try:
        buffer = lzf_decompress(body[8 : 8 + compressed], uncompressed)
    except ValueError as error:
        raise _ContentError(f"binary_compressed data: {error}") from None
    columns: dict[str, np.ndarray] = {}
    offset = 0
    for f in fields:
        if f.name in _PCD_WANTED and f.name not in columns:
            columns[f.name] = np.frombuffer(buffer, f.dtype, count=n, offset=offset)
        offset += n * f.dtype.itemsize * f.count
    return columns


def write_pcd(path: str | Path, cloud: Cloud, data: str = "binary") -> None:
    """Write a PCD v0.7 file readable by PCL: x y z, then normal_x normal_y normal_z, then rgb, all 4 bytes.

    ``data`` is "ascii", "binary" or "binary_compressed". rgb holds the packed 0x00RRGGBB: as TYPE F (the
    integer's bits) in binary data, as TYPE U with integer text in ascii data, as PCL itself writes them.
    """
    path = Path(path)
    if data not in _PCD_DATA:
        raise CloudFormatError(f"{path}: PCD data must be ascii, binary or binary_compressed, not {data!r}")
    columns = [(a, "<f4", cloud.points[:, i]) for i, a in enumerate(_XYZ)]
    if cloud.normals is not None:
        columns += [(a, "<f4", cloud.normals[:, i]) for i, a in enumerate(_PCD_NORMALS)]
    if cloud.colors is not None:
        rgb = cloud.colors.astype(np.uint32)
        columns.append(("rgb", "<u4", rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2]))
    n = len(cloud)
    width, height = (n, 1) if cloud.height is None else (cloud.width, cloud.height)
    types = ["U" if name == "rgb" and data == "ascii" else "F" for name, _, _ in columns]
    header = "\n".join(
        [
            "# .PCD v0.7 - Point Cloud Data file format",
            "VERSION 0.7",
            "FIELDS " + " ".join(name for name, _, _ in columns),
            "SIZE " + " ".join("4" for _ in columns),
            "TYPE " + " ".join(types),
            "COUNT " + " ".join("1" for _ in columns),
            f"WIDTH {width}",
            f"HEIGHT {height}",
            "VIEWPOINT " + " ".join(repr(float(v)) for v in cloud.viewpoint),
            f"POINTS {n}",
            f"DATA {data}\n",
        ]
    ).encode("ascii")
    if data == "ascii":
        body = _ascii_table([values for _, _, values in columns], [name == "rgb" for name, _, _ in columns])
    else:
        records = _records(columns)
        if data == "binary":
            body = records.tobytes()
        else:
            plain = b"".join(records[name].tobytes() for name, _, _ in columns)
            packed = lzf_compress(plain)
            body = struct.pack("<II", len(packed), len(plain)) + packed
    path.write_bytes(header + body)


# ---------------------------------------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_PLY_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_PLY_NORMALS = ("nx", "ny", "nz")
_PLY_COLOURS = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
_PLY_WANTED = {*_XYZ, *_PLY_NORMALS, *_PLY_COLOURS[0], *_PLY_COLOURS[1]}
_TAG = "cyl_locator"  # comments `cyl_locator width W height H` and `cyl_locator viewpoint ...` keep PCD metadata


class _PlyProperty(NamedTuple):
    name: str
    type: str  # numpy type code without byte order, e.g. "f4"
    count_type: str | None  # list properties: the type code of the length prefix, else None


class _PlyElement(NamedTuple):
    name: str
    count: int
    properties: list[_PlyProperty]


class _PlyHeader(NamedTuple):
    order: str  # "" for ascii, "<" or ">" for binary
    elements: list[_PlyElement]
    comments: list[list[str]]  # tokens of each comment line
    start: int  # byte offset of the data


def read_ply(path: str | Path) -> Cloud:
    """Read the vertex element of a PLY file (ascii, binary_little_endian or binary_big_endian)."""
    path = Path(path)
    return _guard(path, _parse_ply, path.read_bytes())


def _parse_ply(raw: bytes) -> Cloud:
    if not raw:
        raise _ContentError("empty file")
    header = _ply_header(raw)
    names = [e.name for e in header.elements]
    if "vertex" not in names:
        raise _ContentError("no vertex element")
    at = names.index("vertex")
    vertex = header.elements[at]
    if any(p.count_type is not None for p in vertex.properties):
        raise _ContentError("list properties in the vertex element are not supported")
    n = vertex.count
    if header.order:
        start = header.start
        for element in header.elements[:at]:
            start = _skip_binary_element(raw, start, element, header.order)
        layout = [(p.name, np.dtype(header.order + p.type), 1) for p in vertex.properties]
        columns = _binary_columns(raw, start, n, layout, _PLY_WANTED, "vertex")
    else:
        skip = sum(e.count for e in header.elements[:at])
        table = _text_rows(raw, header.start, skip, n, len(vertex.properties), "vertex")
        columns = {}
        for i, p in enumerate(vertex.properties):
            if p.name in _PLY_WANTED and p.name not in columns:
                columns[p.name] = _parse_tokens(table[:, i], np.dtype(p.type), p.name)
    points, normals = _points_normals(columns, _PLY_NORMALS, "properties")
    colors = _channels(columns, _PLY_COLOURS[0], "property")
    if colors is None:
        colors = _channels(columns, _PLY_COLOURS[1], "property")
    width, height, viewpoint = _ply_metadata(header.comments, n)
    return Cloud(points, normals, colors, width, height, viewpoint)


def _ply_header(raw: bytes) -> _PlyHeader:
    if raw.split(b"\n", 1)[0].strip() != b"ply":
        raise _ContentError("not a PLY file: the first line is not 'ply'")
    lines, start = _header_lines(raw, "end_header")
    order = None
    elements: list[_PlyElement] = []
    comments: list[list[str]] = []
    for line in lines[1:]:
        keyword, *rest = line.split()
        if keyword == "format":
            if not rest or rest[0] not in _PLY_FORMATS:
                raise _ContentError(f"unknown PLY format {line!r}")
            order = _PLY_FORMATS[rest[0]]
        elif keyword == "comment":
            comments.append(rest)
        elif keyword == "element":
            if len(rest) != 2:
                raise _ContentError(f"bad element line {line!r}")
            elements.append(_PlyElement(rest[0], _int(rest[1], f"element {rest[0]} count"), []))
        elif keyword == "property":
            if not elements:
                raise _ContentError(f"property before any element: {line!r}")
            elements[-1].properties.append(_ply_property(rest, line))
        elif keyword not in ("obj_info", "end_header"):
            raise _ContentError(f"unknown header line {line[:60]!r}")
    if order is None:
        raise _ContentError("header has no format line")
    return _PlyHeader(order, elements, comments, start)


def _ply_property(tokens: list[str], line: str) -> _PlyProperty:
    if len(tokens) == 4 and tokens[0] == "list":
        count_type, value_type, name = tokens[1:]
    elif len(tokens) == 2:
        count_type, (value_type, name) = None, tokens
    else:
        raise _ContentError(f"bad property line {line!r}")
    for type_name in [value_type] if count_type is None else [count_type, value_type]:
        if type_name not in _PLY_TYPES:
            raise _ContentError(f"property {name!r} has unknown type {type_name!r}")
    return _PlyProperty(name, _PLY_TYPES[value_type], count_type and _PLY_TYPES[count_type])


def _skip_binary_element(raw: bytes, start: int, element: _PlyElement, order: str) -> int:
    """The byte offset after all instances of a binary element (list properties make their size vary)."""
    sizes = [np.dtype(p.type).itemsize for p in element.properties]
    if all(p.count_type is None for p in element.properties):
        end = start + element.count * sum(sizes)
    else:
        end = start
        byteorder = "little" if order == "<" else "big"
        for _ in range(element.count):
            for p, size in zip(element.properties, sizes, strict=True):
                if p.count_type is None:
                    end += size
                    continue
                prefix = np.dtype(p.count_type)
                if end + prefix.itemsize > len(raw):
                    raise _ContentError(f"binary data ends inside element {element.name!r}")
                length = int.from_bytes(raw[end : end + prefix.itemsize], byteorder, signed=prefix.kind == "i")
                if length < 0:
                    raise _ContentError(f"element {element.name!r}: list {p.name!r} has a negative length")
                end += prefix.itemsize + length * size
    if end > len(raw):
        raise _ContentError(f"binary data ends inside element {element.name!r}")
    return end


def _ply_metadata(comments: list[list[str]], n: int) -> tuple[int | None, int | None, np.ndarray]:
    """Organized size and viewpoint from this module's comments (others' comments are ignored)."""
    width = height = None
    viewpoint = np.array(_IDENTITY_VIEWPOINT)
    for tokens in comments:
        try:
            if tokens[:2] == [_TAG, "width"] and len(tokens) == 5 and tokens[3] == "height":
                w, h = int(tokens[2]), int(tokens[4])
                if w * h == n and h > 1:
                    width, height = w, h
            elif tokens[:2] == [_TAG, "viewpoint"] and len(tokens) == 9:
                viewpoint = np.array([float(v) for v in tokens[2:]])
        except ValueError:
            continue
    return width, height, viewpoint


def write_ply(path: str | Path, cloud: Cloud, data: str = "binary") -> None:
    """Write a PLY file: float x y z, then float nx ny nz, then uchar red green blue.

    ``data`` is "ascii" or "binary" (binary_little_endian). PLY has no organized size or viewpoint: they go into
    ``comment cyl_locator ...`` lines that :func:`read_ply` reads back and other tools ignore.
    """
    path = Path(path)
    if data not in ("ascii", "binary"):
        raise CloudFormatError(f"{path}: PLY data must be ascii or binary, not {data!r}")
    columns = [(a, "<f4", cloud.points[:, i]) for i, a in enumerate(_XYZ)]
    if cloud.normals is not None:
        columns += [(a, "<f4", cloud.normals[:, i]) for i, a in enumerate(_PLY_NORMALS)]
    if cloud.colors is not None:
        columns += [(a, "u1", cloud.colors[:, i]) for i, a in enumerate(_PLY_COLOURS[0])]
    lines = ["ply", f"format {'ascii' if data == 'ascii' else 'binary_little_endian'} 1.0"]
    lines.append("comment written by cyl_locator, points in metres")
    if cloud.height is not None:
        lines.append(f"comment {_TAG} width {cloud.width} height {cloud.height}")
    lines.append(f"comment {_TAG} viewpoint " + " ".join(repr(float(v)) for v in cloud.viewpoint))
    lines.append(f"element vertex {len(cloud)}")
    lines += [f"property {'uchar' if dtype == 'u1' else 'float'} {name}" for name, dtype, _ in columns]
    header = ("\n".join(lines) + "\nend_header\n").encode("ascii")
    if data == "ascii":
        body = _ascii_table([values for _, _, values in columns], [dtype == "u1" for _, dtype, _ in columns])
    else:
        body = _records(columns).tobytes()
    path.write_bytes(header + body)


# -------------------------------------------------------------------------------------------------- by suffix


def read_cloud(path: str | Path) -> Cloud:
    """Read a .pcd or .ply file (suffix case-insensitive)."""
    return _by_suffix(path, read_pcd, read_ply)(path)


def write_cloud(path: str | Path, cloud: Cloud, data: str = "binary") -> None:
    """Write a .pcd (data ascii / binary / binary_compressed) or .ply (data ascii / binary) file."""
    _by_suffix(path, write_pcd, write_ply)(path, cloud, data)


def _by_suffix(path: str | Path, pcd, ply):
    suffix = Path(path).suffix.lower()
    if suffix not in (".pcd", ".ply"):
        raise CloudFormatError(f"{path}: unknown point-cloud suffix {suffix!r} (expected .pcd or .ply)")
    return pcd if suffix == ".pcd" else ply

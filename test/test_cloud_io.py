import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from cyl_locator.recognition.cloud_io import (
    Cloud,
    CloudFormatError,
    lzf_compress,
    lzf_decompress,
    read_cloud,
    read_pcd,
    read_ply,
    write_cloud,
    write_pcd,
    write_ply,
)

CLOUDS = Path(__file__).parent / "data" / "clouds"
sys.path.insert(0, str(CLOUDS))
import open3d_pcd  # noqa: E402

FORMATS = [
    ("pcd", "ascii"),
    ("pcd", "binary"),
    ("pcd", "binary_compressed"),
    ("ply", "ascii"),
    ("ply", "binary"),
]


def f32(values):
    """What float32 storage keeps of float64 values."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def float_bits(packed):
    """The float32 whose bits are the uint32 `packed` (PCL's rgb field)."""
    return struct.unpack("<f", struct.pack("<I", packed))[0]


@pytest.fixture
def organized():
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.0, 1.0, (12, 3)) + np.array([0.0, 0.0, 1.5])
    points[[1, 6, 11]] = np.nan  # no return: PCL keeps the NaN rows in organized clouds
    normals = rng.normal(size=(12, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[[1, 6, 11]] = np.nan
    colors = rng.integers(0, 256, (12, 3), dtype=np.uint8)
    colors[0] = (255, 255, 255)
    colors[2] = (0, 0, 0)
    viewpoint = np.array([0.1, -0.2, 0.3, np.cos(0.2), 0.0, np.sin(0.2), 0.0])
    return Cloud(points, normals, colors, width=4, height=3, viewpoint=viewpoint)


# ------------------------------------------------------------------------------------------------ round trips


@pytest.mark.parametrize(("suffix", "data"), FORMATS)
def test_round_trip_keeps_values_nan_rows_colours_layout_and_viewpoint(tmp_path, organized, suffix, data):
    path = tmp_path / f"cloud.{suffix}"
    write_cloud(path, organized, data)
    back = read_cloud(path)
    assert len(back) == 12
    assert back.points.dtype == np.float64
    np.testing.assert_array_equal(back.points, f32(organized.points))  # NaN rows compare equal in place
    assert np.isnan(back.points[[1, 6, 11]]).all()
    assert np.isfinite(np.delete(back.points, [1, 6, 11], axis=0)).all()
    np.testing.assert_array_equal(back.normals, f32(organized.normals))
    assert back.colors.dtype == np.uint8
    np.testing.assert_array_equal(back.colors, organized.colors)
    assert (back.width, back.height) == (4, 3)
    np.testing.assert_allclose(back.viewpoint, organized.viewpoint, rtol=0, atol=1e-15)


@pytest.mark.parametrize(("suffix", "data"), FORMATS)
def test_round_trip_of_a_bare_unorganized_cloud(tmp_path, suffix, data):
    points = np.array([[0.5, -0.25, 1.0], [1e-3, 2.0, -3.5], [123.456, 0.0, 7.0]])
    path = tmp_path / f"bare.{suffix}"
    write_cloud(path, Cloud(points), data)
    back = read_cloud(path)
    np.testing.assert_array_equal(back.points, f32(points))
    assert back.normals is None
    assert back.colors is None
    assert back.width is None
    assert back.height is None
    np.testing.assert_array_equal(back.viewpoint, [0, 0, 0, 1, 0, 0, 0])


@pytest.mark.parametrize(("suffix", "data"), FORMATS)
def test_round_trip_of_an_empty_cloud(tmp_path, suffix, data):
    path = tmp_path / f"empty.{suffix}"
    write_cloud(path, Cloud(np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3), np.uint8)), data)
    back = read_cloud(path)
    assert back.points.shape == (0, 3)
    assert back.normals.shape == (0, 3)
    assert back.colors.shape == (0, 3)


def test_compressed_round_trip_of_a_large_scan_is_smaller_than_binary(tmp_path):
    u, v = np.meshgrid(np.linspace(-0.3, 0.3, 200), np.linspace(-0.2, 0.2, 100))
    points = np.column_stack([u.ravel(), v.ravel(), 0.8 + 0.1 * u.ravel()])
    cloud = Cloud(points, width=200, height=100)
    write_pcd(tmp_path / "b.pcd", cloud, "binary")
    write_pcd(tmp_path / "c.pcd", cloud, "binary_compressed")
    assert (tmp_path / "c.pcd").stat().st_size < 0.7 * (tmp_path / "b.pcd").stat().st_size
    back = read_pcd(tmp_path / "c.pcd")
    np.testing.assert_array_equal(back.points, f32(points))
    assert (back.width, back.height) == (200, 100)


def test_written_pcd_header_is_in_pcl_order(tmp_path, organized):
    write_pcd(tmp_path / "a.pcd", organized, "binary")
    raw = (tmp_path / "a.pcd").read_bytes()
    lines = raw.split(b"\n")[:11]
    assert lines[0].startswith(b"#")
    assert [line.split()[0] for line in lines[1:]] == [
        b"VERSION",
        b"FIELDS",
        b"SIZE",
        b"TYPE",
        b"COUNT",
        b"WIDTH",
        b"HEIGHT",
        b"VIEWPOINT",
        b"POINTS",
        b"DATA",
    ]
    assert lines[1] == b"VERSION 0.7"
    assert lines[2] == b"FIELDS x y z normal_x normal_y normal_z rgb"
    assert lines[3] == b"SIZE 4 4 4 4 4 4 4"
    assert lines[4] == b"TYPE F F F F F F F"
    assert lines[5] == b"COUNT 1 1 1 1 1 1 1"
    assert lines[6:8] == [b"WIDTH 4", b"HEIGHT 3"]
    assert lines[9] == b"POINTS 12"
    assert lines[10] == b"DATA binary"
    # the rgb float holds the bits of 0x00RRGGBB, as PCL stores it
    body = raw[raw.index(b"DATA binary\n") + len(b"DATA binary\n") :]
    assert len(body) == 12 * 28
    r, g, b = (int(c) for c in organized.colors[3])
    (bits,) = struct.unpack_from("<I", body, 3 * 28 + 24)
    assert bits == (r << 16 | g << 8 | b)


def test_written_ascii_pcd_stores_rgb_as_pcl_does(tmp_path):
    cloud = Cloud(np.array([[0.25, 0.5, 1.0]]), colors=np.array([[255, 128, 0]], np.uint8))
    write_pcd(tmp_path / "a.pcd", cloud, "ascii")
    lines = (tmp_path / "a.pcd").read_text().splitlines()
    assert "TYPE F F F U" in lines
    assert "WIDTH 1" in lines
    assert "HEIGHT 1" in lines
    assert lines[-1] == f"0.25 0.5 1 {0xFF8000}"


def test_written_ply_header(tmp_path, organized):
    write_ply(tmp_path / "a.ply", organized, "binary")
    raw = (tmp_path / "a.ply").read_bytes()
    header = raw[: raw.index(b"end_header\n")].decode().splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    assert "element vertex 12" in header
    properties = [line for line in header if line.startswith("property")]
    assert properties == [
        "property float x",
        "property float y",
        "property float z",
        "property float nx",
        "property float ny",
        "property float nz",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
    ]
    assert len(raw) - raw.index(b"end_header\n") - len(b"end_header\n") == 12 * (6 * 4 + 3)


def test_suffix_is_case_insensitive(tmp_path):
    cloud = Cloud(np.array([[1.0, 2.0, 3.0]]))
    write_cloud(tmp_path / "A.PCD", cloud)
    write_cloud(tmp_path / "B.Ply", cloud)
    np.testing.assert_array_equal(read_cloud(tmp_path / "A.PCD").points, [[1, 2, 3]])
    np.testing.assert_array_equal(read_cloud(str(tmp_path / "B.Ply")).points, [[1, 2, 3]])
    assert (tmp_path / "A.PCD").read_bytes().startswith(b"# .PCD v0.7")
    assert (tmp_path / "B.Ply").read_bytes().startswith(b"ply\n")


# ------------------------------------------------------------------------------------ PCD files as PCL writes


def write(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


def test_ascii_xyzrgb_with_pcl_float_rgb(tmp_path):
    orange, blue = float_bits(0x00FF8000), float_bits(0x000000FF)  # 2.3e-38 and a denormal
    path = write(
        tmp_path,
        "rgb.pcd",
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
        f"0.93773 0.33763 0 {orange:.9g}\n"
        f"-1.5e-3 2 3.25 {blue:.9e}\n"
        "nan nan nan 0\n",
    )
    cloud = read_pcd(path)
    np.testing.assert_allclose(cloud.points[:2], [[0.93773, 0.33763, 0], [-1.5e-3, 2, 3.25]], rtol=1e-7)
    assert np.isnan(cloud.points[2]).all()
    np.testing.assert_array_equal(cloud.colors, [[255, 128, 0], [0, 0, 255], [0, 0, 0]])
    assert cloud.width is None
    assert cloud.normals is None


def test_ascii_rgb_written_as_integer_by_newer_pcl(tmp_path):
    path = write(
        tmp_path,
        "rgb.pcd",
        "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n"
        f"1 2 3 {0xFFFF8000}\n4 5 6 {0xFF00FF00}\n",
    )
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.colors, [[255, 128, 0], [0, 255, 0]])  # alpha byte ignored


def test_binary_with_padding_count_33_and_ignored_fields(tmp_path):
    record = np.dtype(
        [
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("pad", "u1", 4),
            ("fpfh", "<f4", 33),
            ("intensity", "<f4"),
            ("rgb", "<u4"),
            ("normal_x", "<f4"),
            ("normal_y", "<f4"),
            ("normal_z", "<f4"),
            ("label", "<u2"),
        ]
    )
    data = np.zeros(2, record)
    data["x"], data["y"], data["z"] = [0.5, -1.0], [0.25, 2.0], [1.0, 3.0]
    data["pad"] = 0xAB
    data["fpfh"] = 9.0
    data["intensity"] = [100.0, 200.0]
    data["rgb"] = [0x00102030, 0xFFFFFFFF]
    data["normal_x"], data["normal_y"], data["normal_z"] = [0, 1], [0, 0], [1, 0]
    data["label"] = 7
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\nFIELDS x y z _ fpfh intensity rgb normal_x normal_y normal_z label\n"
        "SIZE 4 4 4 1 4 4 4 4 4 4 2\nTYPE F F F U F F F F F F U\nCOUNT 1 1 1 4 33 1 1 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 1 2 3 0 1 0 0\nPOINTS 2\nDATA binary\n"
    )
    assert record.itemsize == 12 + 4 + 132 + 4 + 4 + 12 + 2
    cloud = read_pcd(write(tmp_path, "pad.pcd", header.encode() + data.tobytes()))
    np.testing.assert_array_equal(cloud.points, [[0.5, 0.25, 1.0], [-1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(cloud.normals, [[0, 0, 1], [1, 0, 0]])
    np.testing.assert_array_equal(cloud.colors, [[0x10, 0x20, 0x30], [255, 255, 255]])
    np.testing.assert_array_equal(cloud.viewpoint, [1, 2, 3, 0, 1, 0, 0])


def test_binary_organized_with_separate_rgb_bytes(tmp_path):
    record = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    data = np.zeros(4, record)
    data["x"] = [0, 1, np.nan, 3]
    data["y"] = [0, 0, np.nan, 1]
    data["z"] = [1, 1, np.nan, 1]
    data["r"], data["g"], data["b"] = [1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]
    header = (
        "VERSION 0.7\nFIELDS x y z r g b\nSIZE 4 4 4 1 1 1\nTYPE F F F U U U\nCOUNT 1 1 1 1 1 1\n"
        "WIDTH 2\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\nDATA binary\n"
    )
    cloud = read_pcd(write(tmp_path, "rgb.pcd", header.encode() + data.tobytes()))
    assert (cloud.width, cloud.height) == (2, 2)
    np.testing.assert_array_equal(cloud.points, [[0, 0, 1], [1, 0, 1], [np.nan] * 3, [3, 1, 1]])
    np.testing.assert_array_equal(cloud.colors, [[1, 5, 9], [2, 6, 10], [3, 7, 11], [4, 8, 12]])
    finite = cloud.finite()
    assert len(finite) == 3
    assert finite.width is None
    np.testing.assert_array_equal(finite.colors, [[1, 5, 9], [2, 6, 10], [4, 8, 12]])


def test_old_0_6_header_without_viewpoint(tmp_path):
    path = write(
        tmp_path,
        "old.pcd",
        b"# .PCD v.6 - Point Cloud Data file format\n"
        b"VERSION .6\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
        b"DATA binary\n" + np.array([[1, 2, 3], [4, 5, 6]], "<f4").tobytes(),
    )
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.viewpoint, [0, 0, 0, 1, 0, 0, 0])


def test_0_5_header_with_columns_and_no_size_type_count(tmp_path):
    path = write(tmp_path, "old.pcd", "COLUMNS x y z\nPOINTS 2\nDATA ascii\n1.5 2 3\r\n\n4 5 6e-1\n")
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points, f32([[1.5, 2, 3], [4, 5, 0.6]]))  # PCL 0.5: F 4 by default
    assert cloud.width is None


def hand_built_compressed_pcd():
    """x = [1, 2], y = [1, 2], z = [0.5, 0.5] stored field by field, LZF-coded by hand."""
    one, two, half = (struct.pack("<f", v) for v in (1.0, 2.0, 0.5))
    stream = (
        bytes([7]) + one + two  # literal run of 8 bytes: all x
        + bytes([6 << 5 | 0, 7])  # back-reference: 6 + 2 = 8 bytes from 8 back: all y
        + bytes([3]) + half  # literal run of 4 bytes: z[0]
        + bytes([2 << 5 | 0, 3])  # back-reference: 2 + 2 = 4 bytes from 4 back: z[1]
    )  # fmt: skip
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary_compressed\n"
    )
    return header.encode(), stream


def test_binary_compressed_built_by_hand(tmp_path):
    header, stream = hand_built_compressed_pcd()
    cloud = read_pcd(write(tmp_path, "c.pcd", header + struct.pack("<II", len(stream), 24) + stream))
    np.testing.assert_array_equal(cloud.points, [[1, 1, 0.5], [2, 2, 0.5]])


def test_binary_compressed_size_words_are_checked(tmp_path):
    header, stream = hand_built_compressed_pcd()
    with pytest.raises(CloudFormatError, match=r"c\.pcd: .*uncompressed size 20 != 24"):
        read_pcd(write(tmp_path, "c.pcd", header + struct.pack("<II", len(stream), 20) + stream))
    with pytest.raises(CloudFormatError, match="shorter than declared"):
        read_pcd(write(tmp_path, "c.pcd", header + struct.pack("<II", len(stream) + 5, 24) + stream))
    with pytest.raises(CloudFormatError, match="decodes to 20 bytes, 24 declared"):
        read_pcd(write(tmp_path, "c.pcd", header + struct.pack("<II", len(stream) - 2, 24) + stream[:-2]))
    with pytest.raises(CloudFormatError, match="too few for its two size words"):
        read_pcd(write(tmp_path, "c.pcd", header + b"\x10\x00"))


def test_binary_compressed_skips_padding_fields_like_pcl(tmp_path):
    values = np.array([[1, 2, 3], [4, 5, 6]], "<f4")
    plain = b"".join(values[:, i].tobytes() for i in range(3))
    packed = lzf_compress(plain)
    header = (
        "VERSION 0.7\nFIELDS x y _ z\nSIZE 4 4 1 4\nTYPE F F U F\nCOUNT 1 1 4 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary_compressed\n"
    )
    cloud = read_pcd(write(tmp_path, "c.pcd", header.encode() + struct.pack("<II", len(packed), 24) + packed))
    np.testing.assert_array_equal(cloud.points, values)


# ---------------------------------------------------------------------------------------------------- PLY files


def test_ascii_ply_with_faces_and_extra_properties(tmp_path):
    path = write(
        tmp_path,
        "mesh.ply",
        "ply\nformat ascii 1.0\ncomment made by hand\nobj_info scanner 3\n"
        "element vertex 3\nproperty float32 x\nproperty float32 y\nproperty float32 z\n"
        "property float confidence\nproperty uint8 diffuse_red\nproperty uint8 diffuse_green\n"
        "property uint8 diffuse_blue\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 0.9 10 20 30\n1.5 0 -2 0.8 40 50 60\n0 1 0 0.7 70 80 90\n3 0 1 2\n",
    )
    cloud = read_ply(path)
    np.testing.assert_array_equal(cloud.points, [[0, 0, 0], [1.5, 0, -2], [0, 1, 0]])
    np.testing.assert_array_equal(cloud.colors, [[10, 20, 30], [40, 50, 60], [70, 80, 90]])
    assert cloud.normals is None


def test_ascii_ply_with_an_element_before_the_vertices(tmp_path):
    path = write(
        tmp_path,
        "m.ply",
        "ply\nformat ascii 1.0\nelement camera 2\nproperty list uchar float k\n"
        "element vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float ny\nproperty float nz\nend_header\n"
        "3 1 2 3\n1 5\n0.1 0.2 0.3 0 0 1\n-4 -5 -6 1 0 0\n",
    )
    cloud = read_ply(path)
    np.testing.assert_array_equal(cloud.points, [[0.1, 0.2, 0.3], [-4, -5, -6]])
    np.testing.assert_array_equal(cloud.normals, [[0, 0, 1], [1, 0, 0]])


def test_binary_big_endian_ply_with_faces_after(tmp_path):
    vertices = np.zeros(2, [("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("s", ">i2"), ("red", "u1"),
                            ("green", "u1"), ("blue", "u1")])  # fmt: skip
    vertices["x"], vertices["y"], vertices["z"] = [0.125, 1.0], [-2.0, 1e-9], [3.0, 4.0]
    vertices["s"] = -3
    vertices["red"], vertices["green"], vertices["blue"] = [1, 4], [2, 5], [3, 6]
    face = b"\x03" + np.array([0, 1, 0], ">i4").tobytes()
    header = (
        "ply\r\nformat binary_big_endian 1.0\r\nelement vertex 2\r\nproperty double x\r\nproperty double y\r\n"
        "property double z\r\nproperty short s\r\nproperty uchar red\r\nproperty uchar green\r\n"
        "property uchar blue\r\nelement face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n"
    )
    cloud = read_ply(write(tmp_path, "be.ply", header.encode() + vertices.tobytes() + face))
    np.testing.assert_array_equal(cloud.points, [[0.125, -2.0, 3.0], [1.0, 1e-9, 4.0]])
    np.testing.assert_array_equal(cloud.colors, [[1, 2, 3], [4, 5, 6]])


def test_binary_ply_with_a_list_element_before_the_vertices(tmp_path):
    lists = b"\x02" + np.array([7, 8], "<i4").tobytes() + b"\x00" + b"\x01" + np.array([9], "<i4").tobytes()
    vertices = np.array([[1, 2, 3], [4, 5, 6]], "<f4").tobytes()
    header = (
        "ply\nformat binary_little_endian 1.0\nelement group 3\nproperty list uint8 int32 ids\n"
        "element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    cloud = read_ply(write(tmp_path, "g.ply", header.encode() + lists + vertices))
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3], [4, 5, 6]])


# -------------------------------------------------------------------------------------------------------- LZF


def test_lzf_round_trips():
    rng = np.random.default_rng(1)
    cases = [
        b"",
        b"x",
        b"ab",
        b"abc",
        b"abcabc",
        rng.integers(0, 256, 50_000, dtype=np.uint8).tobytes(),
        rng.integers(0, 3, 50_000, dtype=np.uint8).tobytes(),
        bytes(100_000),
        b"0123456789abcdef" * 5000 + b"tail",
        rng.integers(0, 256, 9000, dtype=np.uint8).tobytes() * 3,  # repeats just beyond the 8 KiB window
    ]
    for data in cases:
        assert lzf_decompress(lzf_compress(data), len(data)) == data


def test_lzf_window_is_8192_bytes():
    rng = np.random.default_rng(4)
    inside = rng.integers(0, 256, 8192, dtype=np.uint8).tobytes()
    data = inside + inside[:1000]  # repeats at exactly the farthest reachable distance
    assert len(lzf_compress(data)) < len(inside) + len(inside) // 32 + 20
    assert lzf_decompress(lzf_compress(data), len(data)) == data
    outside = rng.integers(0, 256, 8193, dtype=np.uint8).tobytes()
    data = outside + outside[:1000]  # one byte too far to reach
    assert len(lzf_compress(data)) > len(data)
    assert lzf_decompress(lzf_compress(data), len(data)) == data


def test_lzf_compresses_repetitive_data_and_bounds_incompressible_growth():
    repetitive = b"0123456789abcdef" * 5000
    assert len(lzf_compress(repetitive)) < len(repetitive) / 50
    noise = np.random.default_rng(2).integers(0, 256, 32_000, dtype=np.uint8).tobytes()
    assert len(lzf_compress(noise)) <= len(noise) + len(noise) // 32 + 1
    assert lzf_compress(b"") == b""
    assert lzf_compress(b"q") == b"\x00q"


def test_lzf_hand_built_stream_with_long_and_overlapping_references():
    stream = (
        bytes([7]) + b"abcdefgh"  # literal run of 8 bytes
        + bytes([7 << 5 | 0, 3, 7])  # 7 + 3 + 2 = 12 bytes (extra length byte) from 8 back, overlapping itself
        + bytes([0]) + b"z"  # literal "z"
        + bytes([7 << 5 | 0, 5, 0])  # 7 + 5 + 2 = 14 bytes from 1 back: a run of "z"
        + bytes([1 << 5 | 0, 34])  # 1 + 2 = 3 bytes from 35 back: "abc"
    )  # fmt: skip
    expected = b"abcdefgh" + b"abcdefghabcd" + b"z" * 15 + b"abc"
    assert lzf_decompress(stream, len(expected)) == expected


def test_lzf_hand_built_stream_with_an_offset_above_255():
    prefix = bytes(range(256)) + bytes(range(64))
    stream = b"".join(bytes([31]) + prefix[i : i + 32] for i in range(0, 320, 32))  # ten literal runs of 32
    stream += bytes([3 << 5 | 299 >> 8, 299 & 0xFF])  # 3 + 2 = 5 bytes from 300 back
    assert lzf_decompress(stream, 325) == prefix + prefix[20:25]


def test_lzf_rejects_corrupt_streams():
    with pytest.raises(ValueError, match="before the start"):
        lzf_decompress(bytes([0, 65, 1 << 5 | 0, 5]), 4)
    with pytest.raises(ValueError, match="past the end"):
        lzf_decompress(bytes([5, 65, 66]), 6)
    with pytest.raises(ValueError, match="ends inside a back-reference"):
        lzf_decompress(bytes([0, 65, 7 << 5]), 10)
    with pytest.raises(ValueError, match="more than the 2 bytes"):
        lzf_decompress(bytes([2, 65, 66, 67]), 2)


def test_lzf_agrees_with_liblzf():
    import lzf  # noqa: PLC0415 (python-lzf, liblzf's C code: a test requirement, missing fails this test only)

    rng = np.random.default_rng(3)
    scan = np.linspace(0.0, 1.0, 30_000, dtype=np.float32) + rng.normal(0, 1e-4, 30_000).astype(np.float32)
    for data in [
        b"a",
        b"0123456789abcdef" * 3000,
        rng.integers(0, 256, 40_000, dtype=np.uint8).tobytes(),
        rng.integers(0, 4, 40_000, dtype=np.uint8).tobytes(),
        scan.tobytes(),
    ]:
        assert lzf.decompress(lzf_compress(data), len(data)) == data
        theirs = lzf.compress(data, 2 * len(data) + 16)
        assert lzf_decompress(theirs, len(data)) == data


def test_a_binary_compressed_pcd_written_by_open3d_is_read():
    """Our LZF reader on another writer's file (test/data/clouds/open3d_pcd.py says how it was made)."""
    points, normals, colors = open3d_pcd.cloud_values()
    cloud = read_pcd(CLOUDS / "open3d_binary_compressed.pcd")
    assert np.array_equal(cloud.points, f32(points)) and np.array_equal(cloud.normals, f32(normals))
    assert np.array_equal(cloud.colors, colors) and cloud.width is None


# ------------------------------------------------------------------------------------------------- bad input

PCD_HEADER = (
    "VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {type}\nCOUNT {count}\n"
    "WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
)


def pcd_header(**changes):
    values = dict(fields="x y z", size="4 4 4", type="F F F", count="1 1 1", width=2, height=1, points=2, data="ascii")
    return PCD_HEADER.format(**{**values, **changes})


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (pcd_header(fields="a b c") + "1 2 3\n4 5 6\n", "no x, y, z fields"),
        (pcd_header(type="F F F", size="4 4 2") + "1 2 3\n4 5 6\n", "unsupported SIZE 2 / TYPE F"),
        (pcd_header(type="F F I", size="4 4 3") + "1 2 3\n4 5 6\n", "unsupported SIZE 3 / TYPE I"),
        (pcd_header(size="4 4") + "1 2 3\n4 5 6\n", "SIZE has 2 values but FIELDS names 3"),
        (pcd_header(type="F F F F") + "1 2 3\n4 5 6\n", "TYPE has 4 values but FIELDS names 3"),
        (pcd_header(count="1 1") + "1 2 3\n4 5 6\n", "COUNT has 2 values"),
        (pcd_header(count="1 1 2") + "1 2 3 3\n4 5 6 6\n", "field 'z' has COUNT 2"),
        (pcd_header(points=3, width=3) + "1 2 3\n4 5 6\n", "3 points declared, 2 data lines"),
        (pcd_header(data="binary").encode() + bytes(20), "24 bytes, file holds 20"),
        (pcd_header(data="zipped") + "1 2 3\n4 5 6\n", "unknown DATA kind 'zipped'"),
        (pcd_header(width=3, height=1) + "1 2 3\n4 5 6\n", "WIDTH 3 x HEIGHT 1 != POINTS 2"),
        (pcd_header() + "1 2 3\n4 5\n", "point 1 has 2 values, expected 3"),
        (pcd_header() + "1 2 3\n4 five 6\n", "field 'y' holds a value that is not a float32 number"),
        (
            pcd_header(fields="x y z r g b", size="4 4 4 4 4 4", type="F F F F F F", count="1 1 1 1 1 1")
            + "1 2 3 0.5 0.5 0.5\n4 5 6 1 1 1\n",
            "colour field 'r' must be 8-bit unsigned",
        ),
        (pcd_header().replace("POINTS 2\n", ""), "no POINTS line"),
        (pcd_header().replace("DATA ascii\n", ""), "no DATA line"),
        (pcd_header().replace("VIEWPOINT 0 0 0 1 0 0 0", "VIEWPOINT 0 0 0"), "VIEWPOINT must hold 7 values"),
        (pcd_header().replace("WIDTH 2", "WIDTH two"), "WIDTH must be an integer"),
        ("SPEED 7\n" + pcd_header() + "1 2 3\n4 5 6\n", "unknown header line 'SPEED 7'"),
        ("", "empty file"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not ASCII text"),
    ],
)
def test_bad_pcd_files(tmp_path, content, words):
    path = write(tmp_path, "bad.pcd", content)
    with pytest.raises(CloudFormatError) as error:
        read_cloud(path)
    assert str(error.value).startswith(str(path) + ": ")
    assert words in str(error.value)


PLY_XYZ = "property float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("", "empty file"),
        (
            "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n",
            "no vertex element",
        ),
        ("PLY file\nformat ascii 1.0\n", "not a PLY file"),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            "no x, y, z properties",
        ),
        ("ply\nformat ascii 1.0\nelement vertex 2\n" + PLY_XYZ + "end_header\n1 2 3\n", "2 vertices declared"),
        (
            "ply\nformat binary_little_endian 1.0\nelement vertex 2\n" + PLY_XYZ + "end_header\n" + "x" * 23,
            "2 vertices x 12 bytes = 24 bytes, file holds 23",
        ),
        ("ply\nformat binary_middle_endian 1.0\nelement vertex 0\n" + PLY_XYZ + "end_header\n", "unknown PLY format"),
        ("ply\nelement vertex 0\n" + PLY_XYZ + "end_header\n", "no format line"),
        ("ply\nformat ascii 1.0\nelement vertex 0\nproperty float128 x\nend_header\n", "unknown type 'float128'"),
        ("ply\nformat ascii 1.0\nelement vertex 1\n" + PLY_XYZ, "no end_header line"),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\n" + PLY_XYZ + "property list uchar int i\nend_header\n1 2 3 0\n",
            "list properties in the vertex element",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\n" + PLY_XYZ + "property float red\nproperty float green\n"
            "property float blue\nend_header\n1 2 3 0.5 0.5 0.5\n",
            "colour property 'red' must be 8-bit unsigned",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\n" + PLY_XYZ + "property uchar red\nproperty uchar green\n"
            "property uchar blue\nend_header\n1 2 3 255 256 0\n",
            "'green' holds a value outside the range of uint8",
        ),
        (
            "ply\nformat binary_little_endian 1.0\nelement group 1\nproperty list int int ids\nelement vertex 0\n"
            + PLY_XYZ
            + "end_header\n"
            + "\xff\xff\xff\xff",
            "negative length",
        ),
        (
            "ply\nformat binary_little_endian 1.0\nelement camera 2\nproperty double f\nelement vertex 0\n"
            + PLY_XYZ
            + "end_header\n"
            + "\x00" * 8,
            "binary data ends inside element 'camera'",
        ),
    ],
)
def test_bad_ply_files(tmp_path, content, words):
    path = write(tmp_path, "bad.ply", content.encode("latin-1"))
    with pytest.raises(CloudFormatError) as error:
        read_cloud(path)
    assert str(error.value).startswith(str(path) + ": ")
    assert words in str(error.value)


def test_unknown_suffix_and_data_kind(tmp_path):
    cloud = Cloud(np.zeros((1, 3)))
    with pytest.raises(CloudFormatError, match=r"scan\.xyz: unknown point-cloud suffix '\.xyz'"):
        read_cloud(tmp_path / "scan.xyz")
    with pytest.raises(CloudFormatError, match="unknown point-cloud suffix ''"):
        write_cloud(tmp_path / "scan", cloud)
    with pytest.raises(CloudFormatError, match="PLY data must be ascii or binary, not 'binary_compressed'"):
        write_cloud(tmp_path / "a.ply", cloud, "binary_compressed")
    with pytest.raises(CloudFormatError, match="PCD data must be ascii, binary or binary_compressed"):
        write_pcd(tmp_path / "a.pcd", cloud, "lzf")
    assert not (tmp_path / "a.ply").exists()


def test_unreadable_path_raises_oserror(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_cloud(tmp_path / "missing.pcd")
    (tmp_path / "dir.ply").mkdir()
    with pytest.raises(OSError):
        read_cloud(tmp_path / "dir.ply")


@pytest.mark.parametrize(("suffix", "data"), FORMATS)
def test_damaged_files_raise_only_cloud_format_error(tmp_path, organized, suffix, data):
    path = tmp_path / f"good.{suffix}"
    write_cloud(path, organized, data)
    good = path.read_bytes()
    rng = np.random.default_rng(len(good))
    damaged = [good[:cut] for cut in rng.integers(0, len(good), 40)]
    for _ in range(80):
        flipped = bytearray(good)
        flipped[rng.integers(0, len(good))] = rng.integers(0, 256)
        damaged.append(bytes(flipped))
    failures = 0
    for content in damaged:
        path.write_bytes(content)
        try:
            cloud = read_cloud(path)
        except CloudFormatError as error:
            assert str(error).startswith(str(path))
            failures += 1
        else:
            assert cloud.points.shape[1] == 3
    assert failures >= 20  # most truncations must be caught


# ----------------------------------------------------------------------------------------------------- Cloud


def test_cloud_select_finite_and_validation(organized):
    picked = organized.select(np.array([3, 0]))
    np.testing.assert_array_equal(picked.points, organized.points[[3, 0]])
    np.testing.assert_array_equal(picked.normals, organized.normals[[3, 0]])
    np.testing.assert_array_equal(picked.colors, organized.colors[[3, 0]])
    assert picked.width is None
    np.testing.assert_array_equal(picked.viewpoint, organized.viewpoint)
    mask = np.zeros(12, bool)
    mask[[2, 5]] = True
    np.testing.assert_array_equal(organized.select(mask).colors, organized.colors[[2, 5]])
    finite = organized.finite()
    assert len(finite) == 9
    assert np.isfinite(finite.points).all()
    np.testing.assert_array_equal(finite.colors, np.delete(organized.colors, [1, 6, 11], axis=0))
    assert (finite.width, finite.height) == (None, None)
    with pytest.raises(ValueError, match="points must be"):
        Cloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="normals must be"):
        Cloud(np.zeros((4, 3)), normals=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="colors must be integers"):
        Cloud(np.zeros((1, 3)), colors=np.array([[0, 300, 0]]))
    with pytest.raises(ValueError, match=r"width 3 x height 2 != 4 points"):
        Cloud(np.zeros((4, 3)), width=3, height=2)
    with pytest.raises(ValueError, match="7 values"):
        Cloud(np.zeros((4, 3)), viewpoint=np.zeros(4))
    assert Cloud(np.zeros((1, 3)), colors=np.array([[1, 2, 3]])).colors.dtype == np.uint8

"""The cloud in open3d_binary_compressed.pcd, and how it was written: by Open3D, an independent PCD writer.

``open3d_binary_compressed.pcd`` was made once in a scratch venv (``pip install open3d-cpu==0.20.0``, which
needs the system's libusb-1.0) with ``python open3d_pcd.py open3d_binary_compressed.pcd``. The tests read
it with our reader and compare it to :func:`cloud_values`; they need no Open3D.
"""

import sys

import numpy as np


def cloud_values() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (m), unit normals and RGB colours of a 24 x 16 grid on a gently waved face 0.4 m away."""
    u, v = (a.ravel().astype(float) for a in np.meshgrid(np.arange(24), np.arange(16)))
    points = np.stack([0.004 * u - 0.05, 0.004 * v - 0.03, 0.4 + 0.002 * np.sin(u / 3.0) * np.cos(v / 2.0)], axis=1)
    normals = np.stack([0.1 * np.sin(u / 5.0), 0.1 * np.cos(v / 4.0), -np.ones_like(u)], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    colors = np.stack([(10 * u) % 256, (15 * v) % 256, np.full_like(u, 200)], axis=1).astype(np.uint8)
    return points, normals, colors


def main(path: str) -> None:
    """Write the cloud with Open3D as a binary_compressed PCD."""
    import open3d as o3d  # noqa: PLC0415 (only to make the file)

    points, normals, colors = cloud_values()
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(points)
    cloud.normals = o3d.utility.Vector3dVector(normals)
    cloud.colors = o3d.utility.Vector3dVector(colors / 255.0)
    if not o3d.io.write_point_cloud(path, cloud, write_ascii=False, compressed=True):
        raise SystemExit(f"Open3D could not write {path}")


if __name__ == "__main__":
    main(sys.argv[1])

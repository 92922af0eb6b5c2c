"""cyl-cloud cluster / register / recognize on simulated clouds written as PCD and PLY files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cyl_locator.parts import load_parts
from cyl_locator.recognition.cloud_filters import voxel_downsample
from cyl_locator.recognition.cloud_io import Cloud, write_cloud
from cyl_locator.recognition.part_views import DepthCamera, part_views
from cyl_locator.robot.poses import angle_between, rotation_matrix, transform
from cyl_locator.sim.tabletop import depth_cloud, random_scene

PARTS = load_parts()
CAMERA = DepthCamera()


def run(*args: str) -> tuple[int, dict]:
    exe = Path(sys.executable).parent / "cyl-cloud"
    proc = subprocess.run([exe, *map(str, args)], capture_output=True, text=True, timeout=120)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout + proc.stderr
    return proc.returncode, json.loads(lines[0])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Three parts and two balls on a table, as a binary_compressed PCD, with the truth."""
    rng = np.random.default_rng(21)
    tabletop, names = random_scene(PARTS, rng, n_parts=3, n_clutter=2)
    points, label = depth_cloud(tabletop, CAMERA, rng)
    path = tmp_path_factory.mktemp("scene") / "scene.pcd"
    write_cloud(path, Cloud(points), "binary_compressed")
    return path, tabletop, names, points, label


def test_cluster_finds_each_object_on_the_table(scene):
    path, _, _, points, label = scene
    code, out = run("cluster", "--cloud", path, "--voxel", "0.003", "--tolerance", "0.008", "--min-size", "100",
                    "--remove-plane")
    assert code == 0 and out["ok"] and len(out["clusters"]) == 5
    truth = [voxel_downsample(points[label == k], 0.003).mean(axis=0) for k in range(3)]
    for centre in truth:  # each part's visible points centre lies inside one cluster's box, near its centroid
        inside = [c for c in out["clusters"] if np.all(np.array(c["bbox_min"]) <= centre)
                  and np.all(centre <= np.array(c["bbox_max"]))]
        assert len(inside) == 1 and np.linalg.norm(np.array(inside[0]["centroid"]) - centre) < 0.01
    code, flat = run("cluster", "--cloud", path, "--voxel", "0.003", "--tolerance", "0.008")
    table = flat["clusters"][0]  # without plane removal the table joins everything standing on it
    assert code == 0 and all(np.all(np.array(table["bbox_min"]) <= c) and np.all(c <= np.array(table["bbox_max"]))
                             for c in truth)


@pytest.mark.parametrize("method", ["point", "plane"])
def test_register_recovers_a_known_motion(tmp_path, scene, method):
    _, _, _, points, label = scene
    target = points[label >= 0]
    c = target.mean(axis=0)
    r = rotation_matrix(np.deg2rad([2.0, -3.0, 2.5]))
    truth = transform(r, c - r @ c + [0.004, 0.003, -0.005])
    write_cloud(tmp_path / "target.ply", Cloud(target))
    write_cloud(tmp_path / "source.pcd", Cloud((target - truth[:3, 3]) @ truth[:3, :3]), "ascii")
    code, out = run("register", "--source", tmp_path / "source.pcd", "--target", tmp_path / "target.ply",
                    "--max-corr", "0.02", "--iters", "80", "--method", method)
    found = np.array(out["transform"])
    assert code == 0 and out["fitness"] > 0.99 and out["rmse"] < 1e-4 and out["iterations"] <= 80
    assert np.linalg.norm(found[:3, 3] - truth[:3, 3]) < 1e-4 and np.degrees(angle_between(found, truth)) < 0.01


def test_recognize_names_the_templates_and_their_poses(tmp_path, scene):
    path, tabletop, names, _, _ = scene
    args, view_pose = [], {}
    for name in ("bobbin", "cloth_roll", "unwinding_disk"):
        tilts = range(0, 70, 10)
        for tilt, (points, camera_T_part) in zip(tilts, part_views(PARTS[name], CAMERA, tilts), strict=True):
            file = tmp_path / f"{name}_{tilt}.pcd"
            write_cloud(file, Cloud(points))
            args += ["--template", file]
            view_pose[file.name] = camera_T_part
    code, out = run("recognize", "--scene", path, *args)
    assert code == 0 and out["ok"] and len(out["objects"]) == 3 and out["clusters"] == 5
    found = [(o["template"], np.array(o["pose"]) @ view_pose[o["template"]]) for o in out["objects"]]
    for placed, name in zip(tabletop.parts, names, strict=True):
        near = [(t, pose) for t, pose in found if np.linalg.norm(pose[:3, 3] - placed.pose.centre) < 0.02]
        assert len(near) == 1 and near[0][0].startswith(name)
        scene_T_part = near[0][1]
        assert np.linalg.norm(scene_T_part[:3, 3] - placed.pose.centre) < 0.002
        assert np.degrees(np.arccos(scene_T_part[:3, 2] @ placed.pose.normal)) < 1.0


@pytest.mark.parametrize(("content", "code", "words"), [
    (None, 2, "No such file"),
    ("", 1, "empty"),
    ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
     "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\nnan nan nan\nnan nan nan\n", 1, "no finite points"),
    ("# .PCD v0.7\nVERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
     "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n", 1, "x, y, z"),
])
def test_bad_clouds_are_clear_errors(tmp_path, content, code, words):
    path = tmp_path / "bad.pcd"
    if content is not None:
        path.write_text(content)
    for command in (["cluster", "--cloud", path], ["register", "--source", path, "--target", path],
                    ["recognize", "--scene", path, "--template", path]):
        status, out = run(*command)
        assert status == code and not out["ok"] and words in out["error"], out


def test_recognize_with_the_simulator_database_gives_part_poses(tmp_path, scene):
    path, tabletop, names, _, _ = scene
    code, built = run("templates", "--out", tmp_path / "db.npz")
    assert code == 0 and built["templates"] == 39
    code, out = run("recognize", "--scene", path, "--database", tmp_path / "db.npz")
    assert code == 0 and len(out["objects"]) == 3
    for obj in out["objects"]:
        part_pose = np.array(obj["part_pose"])
        k = int(np.argmin([np.linalg.norm(p.pose.centre - part_pose[:3, 3]) for p in tabletop.parts]))
        assert obj["template"] == names[k] and obj["coverage"] > 0.5
        assert np.linalg.norm(part_pose[:3, 3] - tabletop.parts[k].pose.centre) < 0.002

"""cyl-cloud: point-cloud tools of the coarse recogniser (PCD / PLY files, metres, one JSON object on stdout).

``cluster``: Euclidean clusters of a cloud; ``register``: ICP of one cloud onto another; ``recognize``:
which templates are in a scene and where (template-to-scene transforms); ``templates``: the template
database of the part table.
"""

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from cyl_locator.cli.arguments import EXIT_FAILED, EXIT_OK, EXIT_USAGE, JsonArgumentParser, number
from cyl_locator.parts import PartTableError, load_parts
from cyl_locator.recognition.cloud_filters import CloudError, estimate_normals
from cyl_locator.recognition.cloud_io import Cloud, CloudFormatError, read_cloud
from cyl_locator.recognition.icp import METHODS, icp
from cyl_locator.recognition.part_views import DepthCamera, part_templates
from cyl_locator.recognition.recognize import Settings, recognize, segment
from cyl_locator.recognition.templates import TemplateDatabase, make_template

DEFAULTS = Settings()


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-cloud``."""
    parser = JsonArgumentParser(prog="cyl-cloud", description="Point-cloud tools (PCD ascii/binary/"
                                     "binary_compressed and PLY; metres). Each prints one JSON object on stdout; "
                                     "on bad input {\"ok\": false, \"error\": ...} and a non-zero exit.")
    sub = parser.add_subparsers(dest="command", required=True)
    cl = sub.add_parser("cluster", help="Euclidean clusters (optionally after removing the dominant plane)",
                        description="Voxel grid (optional), dominant-plane removal (optional), Euclidean cluster "
                        "extraction on a KD-tree. Prints {\"clusters\": [{\"size\", \"centroid\", \"bbox_min\", "
                        "\"bbox_max\"}, ...]}, largest first.")
    cl.add_argument("--cloud", type=Path, required=True, help="PCD or PLY file")
    cl.add_argument("--voxel", type=number(at_least=0.0), default=0.0, help="voxel grid size in m (default 0: none)")
    cl.add_argument("--tolerance", type=number(above=0.0), default=0.01,
                    help="cluster distance tolerance in m (default 0.01)")
    cl.add_argument("--min-size", type=number(int, at_least=1), default=50,
                    help="smallest cluster in points (default 50)")
    cl.add_argument("--max-size", type=number(int, at_least=1), help="largest cluster in points (default: no limit)")
    cl.add_argument("--remove-plane", action="store_true", help="remove the dominant plane (a table) first")
    cl.add_argument("--plane-threshold", type=number(above=0.0), default=DEFAULTS.plane_threshold,
                    help=f"plane inlier distance in m (default {DEFAULTS.plane_threshold})")
    rg = sub.add_parser("register", help="ICP of a source cloud onto a target cloud",
                        description="Point-to-plane (target normals from the file or estimated) or point-to-point "
                        "ICP from the identity. Prints {\"transform\": 4x4 target_T_source, \"fitness\", \"rmse\", "
                        "\"iterations\"}: fitness is the share of source points within --max-corr of the target.")
    rg.add_argument("--source", type=Path, required=True, help="PCD or PLY file moved onto the target")
    rg.add_argument("--target", type=Path, required=True, help="PCD or PLY file")
    rg.add_argument("--max-corr", type=number(above=0.0), default=0.01,
                    help="correspondence distance in m (default 0.01)")
    rg.add_argument("--iters", type=number(int, at_least=1, at_most=10_000), default=50,
                    help="maximum iterations (default 50)")
    rg.add_argument("--method", choices=METHODS, default="plane", help="error metric (default plane)")
    rc = sub.add_parser("recognize", help="find the templates in a scene cloud",
                        description="Segments the scene (voxel grid, table plane, outliers, Euclidean clusters), "
                        "matches each cluster's VFH signature to the templates' and registers the nearest ones by "
                        "ICP. Prints {\"objects\": [{\"template\": file name, \"pose\": 4x4 template->scene, "
                        "\"fitness\", \"rmse\"}, ...]}. Templates are views of a part in their sensor's frame "
                        "(PCD VIEWPOINT is used), or a --database built from the simulator.")
    rc.add_argument("--scene", type=Path, required=True, help="PCD or PLY file (sensor frame)")
    rc.add_argument("--template", type=Path, action="append", default=[], help="template PCD or PLY (repeatable)")
    rc.add_argument("--database", type=Path, help="template database (.npz) instead of / besides --template")
    rc.add_argument("--voxel", type=number(above=0.0),
                    help=f"voxel size in m (default: the database's, else {DEFAULTS.voxel})")
    rc.add_argument("--tolerance", type=number(above=0.0), default=DEFAULTS.tolerance,
                    help=f"cluster tolerance in m (default {DEFAULTS.tolerance})")
    rc.add_argument("--min-size", type=number(int, at_least=1), default=DEFAULTS.min_size,
                    help=f"smallest cluster after the voxel grid (default {DEFAULTS.min_size})")
    rc.add_argument("--keep-plane", action="store_true", help="do not remove the dominant plane")
    rc.add_argument("--min-fitness", type=number(at_least=0.0, at_most=1.0), default=DEFAULTS.min_fitness,
                    help=f"smallest ICP fitness of a recognised object (default {DEFAULTS.min_fitness})")
    tp = sub.add_parser("templates", help="build the template database of the part table (simulated views)",
                        description="Renders every part of the part table alone from the depth camera, one view per "
                        "face tilt (0-60°), and writes the views' points, normals and VFH signatures as one .npz "
                        "for `recognize --database` and the recognizer node's templates_file.")
    tp.add_argument("--out", type=Path, required=True, help=".npz file to write")
    tp.add_argument("--parts", type=Path, help="part table (default: the package's config/parts.yaml)")
    tp.add_argument("--voxel", type=number(above=0.0), default=DEFAULTS.voxel,
                    help=f"voxel size in m (default {DEFAULTS.voxel})")
    return parser


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _load(path: Path) -> Cloud:
    """The finite points of a cloud file; CloudError when none are left."""
    cloud = read_cloud(path)
    finite = cloud.finite()
    if len(finite) == 0:
        raise CloudError(f"{path}: no finite points ({len(cloud)} in the file)" if len(cloud)
                         else f"{path}: empty cloud")
    return finite


def _cluster(args: argparse.Namespace) -> dict:
    cloud = _load(args.cloud)
    settings = replace(DEFAULTS, voxel=args.voxel, remove_plane=args.remove_plane,
                       plane_threshold=args.plane_threshold, tolerance=args.tolerance, min_size=args.min_size,
                       max_size=args.max_size, outlier_std=np.inf)
    seg = segment(cloud.points, settings, cloud.viewpoint[:3])
    record = {"clusters": [{"size": c.size, "centroid": c.centroid.tolist(), "bbox_min": c.bbox_min.tolist(),
                            "bbox_max": c.bbox_max.tolist()} for c in seg.clusters],
              "points": len(cloud), "points_clustered": len(seg.points)}
    if seg.plane is not None:
        record["plane"] = {"normal": seg.plane.normal.tolist(), "d": seg.plane.d}
    return record


def _register(args: argparse.Namespace) -> dict:
    source, target = _load(args.source), _load(args.target)
    normals = None
    if args.method == "plane":
        normals = target.normals if target.normals is not None else estimate_normals(target.points, 16,
                                                                                    target.viewpoint[:3])
    result = icp(source.points, target.points, None, args.max_corr, args.iters, args.method, normals)
    return {"transform": result.transform.tolist(), "fitness": result.fitness,
            "rmse": result.rmse if np.isfinite(result.rmse) else None, "iterations": result.iterations,
            "converged": result.converged}


def _recognize(args: argparse.Namespace) -> dict:
    if not args.template and args.database is None:
        raise CloudError("give at least one --template or a --database")
    scene = _load(args.scene)
    database = TemplateDatabase.load(args.database) if args.database else None
    voxel = args.voxel if args.voxel is not None else database.voxel if database else DEFAULTS.voxel
    settings = replace(DEFAULTS, voxel=voxel, tolerance=args.tolerance, min_size=args.min_size,
                       remove_plane=not args.keep_plane, min_fitness=args.min_fitness)
    templates = database.templates if database else []
    for path in args.template:
        cloud = _load(path)
        templates.append(make_template(path.name, cloud.points, settings.voxel, viewpoint=cloud.viewpoint[:3]))
    seg, matches = recognize(scene.points, TemplateDatabase(templates, settings.voxel), settings,
                             viewpoint=scene.viewpoint[:3])
    objects = []
    for m in matches:
        entry = {"template": m.name, "pose": m.scene_T_template.tolist(), "fitness": m.fitness, "rmse": m.rmse,
                 "coverage": m.coverage, "cluster_size": m.cluster.size, "signature_distance": m.signature_distance}
        if m.template < len(templates) - len(args.template):  # a database view: its part frame is known
            entry["part_pose"] = m.scene_T_part.tolist()
        objects.append(entry)
    return {"objects": objects, "clusters": len(seg.clusters)}


def _templates(args: argparse.Namespace) -> dict:
    try:
        parts = load_parts(args.parts)
    except PartTableError as err:
        raise CloudError(str(err)) from None
    database = part_templates(parts, DepthCamera(), args.voxel)
    database.save(args.out)
    return {"templates": len(database.templates), "parts": database.names, "voxel": args.voxel, "out": str(args.out)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-cloud``."""
    args = build_parser().parse_args(argv)
    try:
        record = {"cluster": _cluster, "register": _register, "recognize": _recognize,
                  "templates": _templates}[args.command](args)
    except OSError as err:
        _emit({"ok": False, "error": f"{err.filename or ''}: {err.strerror or err}"})
        return EXIT_USAGE
    except (CloudError, CloudFormatError, ValueError) as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_FAILED
    _emit({"ok": True, **record})
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

"""Locator benchmark: accuracy and speed on our scene families and on pairs we did not render. ``make bench``.

Default family: 60 scenes inside ±35 mm / ±10° and 30 inside ±50 mm / ±15° of the simulated cell (random
part from the table, pose, lighting), plus every bad case twice. Randomised family (``cyl-sim --family
randomized``): 100 in-range scenes of development seeds and 50 of a held-out seed range no threshold is
chosen on, each with its own rig, projector, part (any size, fillet, bore; a share are table parts a few per
cent off), light, background and sensor, reported per condition. Pairs another renderer made: the Mitsuba 3
family (bench/mitsuba_family.py: the shipped test/data/mitsuba scenes and any rendered into
bench/cache/mitsuba) and the field pairs (``../shared/field_pairs``, where present). The locator gets the
rendering rig and the package's part table (config/parts.yaml), nothing else the renderer knows. One OpenCV
thread. Each pair is measured once more with the coarse lines' directions reversed (an arbitrary change):
how far the figures move is their noise floor. Writes bench/results/locator.md, locator.json and PNG plots,
naming the commit measured.

``make bench`` runs a quarter to a third of each family (20 + 10 default scenes, 25 + 15 randomised, each bad
case once, every pair another renderer made): about 6 minutes. ``--full`` runs the sets above (about 20
minutes).
"""

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads: one BLAS thread, as the package's processes

import cv2
import matplotlib
import numpy as np
import scipy

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.heap import keep_freed_memory
from cyl_locator.locate import cross
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.family import conditions, randomized_scene
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scenarios import BAD_CASES, bad_scene, random_scene
from cyl_locator.sim.scene import load_sim_config
from cyl_locator.sim.truth import ground_truth

sys.path.insert(0, str(Path(__file__).parent))
import provenance
from peers import pointwise, sgbm

MEASURES = ("bench/locator.py", "cyl_locator/compiled.py", "cyl_locator/heap.py",
            "bench/peers.py", "cyl_locator/locate/", "cyl_locator/calibration/__init__.py",
            "cyl_locator/calibration/rig.py", "cyl_locator/calibration/distortion.py",
            "cyl_locator/calibration/lens_kernels.py",
            "cyl_locator/calibration/files.py", "cyl_locator/calibration/errors.py",
            "cyl_locator/calibration/laser_planes.py", "cyl_locator/parts.py", "cyl_locator/sim/__init__.py",
            "cyl_locator/sim/render.py", "cyl_locator/sim/scene.py", "cyl_locator/sim/scenarios.py",
            "cyl_locator/sim/family.py", "cyl_locator/sim/laser.py", "cyl_locator/sim/geometry.py",
            "cyl_locator/sim/texture.py", "cyl_locator/sim/truth.py", "cyl_locator/recognition/part_model.py",
            "config/parts.yaml", "config/sim.yaml", "config/stereo.yaml", "test/data/mitsuba/")
RESULTS = Path(__file__).parent / "results"
DEFAULT_SETS = (("in-range ±35 mm / ±10°", 60, 0.035, 10.0), ("wide ±50 mm / ±15°", 30, 0.050, 15.0))
RANDOMIZED = ("randomised, in range ±35 mm / ±10°", 100)
HELD_OUT = ("randomised, held-out seeds", 50)
QUICK = {"in-range ±35 mm / ±10°": 20, "wide ±50 mm / ±15°": 10, RANDOMIZED[0]: 25, HELD_OUT[0]: 15}
ROOT = Path(__file__).resolve().parents[1]
EXTERNAL = (("Mitsuba 3 family", (ROOT / "test" / "data" / "mitsuba", Path(__file__).parent / "cache" / "mitsuba")),
            ("field pairs", (ROOT.parent / "shared" / "field_pairs",)))
SIGMA_COVERAGE = 2.0  # an honest σ: the radial error within this many σ
METHODS = ("ours", "pointwise", "sgbm")
LABELS = {"ours": "cyl_locator", "pointwise": "(a) point-wise triangulation, stripe ends (published method)",
          "sgbm": "(b) SGBM + RANSAC plane, outline circle (rectify + disparity time)"}
TARGETS = {"success": 0.97, "plane_max": 0.05, "radial_median": 0.15, "radial_p95": 0.4, "radial_max": 0.8,
           "normal_max": 0.2, "radius_median": 0.2}


def errors(position: np.ndarray, normal: np.ndarray, truth: dict) -> dict:
    """Error components (mm, degrees) of a measured pose against the truth."""
    c, n = np.array(truth["centre"]), np.array(truth["normal"])
    e = position - c
    along = float(e @ n)
    return {"plane_mm": 1000 * abs(along), "radial_mm": 1000 * float(np.linalg.norm(e - along * n)),
            "centre_mm": 1000 * float(np.linalg.norm(e)),
            "normal_deg": float(np.degrees(np.arccos(np.clip(normal @ n, -1, 1))))}


def stats(values: list[float]) -> str:
    """Median / 95th percentile / max, or a dash."""
    if not values:
        return "–"
    v = np.array(values)
    return f"{np.median(v):.3f} / {np.percentile(v, 95):.3f} / {v.max():.3f}"


def external_pairs(roots: tuple[Path, ...]) -> list[tuple[str, Path, Path]]:
    """(name, pair folder, stereo.yaml) of every folder under ``roots`` holding left.png, right.png, truth.json.

    A pair's stereo.yaml is in its folder or in its family's (the folder above).
    """
    pairs = []
    for root in roots:
        for folder in sorted(p.parent for p in root.glob("**/truth.json")):
            calib = next((c for c in (folder / "stereo.yaml", folder.parent / "stereo.yaml") if c.exists()), None)
            if calib is not None and (folder / "left.png").exists() and (folder / "right.png").exists():
                pairs.append((f"{folder.parent.name}/{folder.name}", folder, calib))
    seen, out = set(), []
    for name, folder, calib in pairs:  # a cached scene also shipped as test data counts once
        key = (folder / "truth.json").read_text()
        if key not in seen:
            seen.add(key)
            out.append((name, folder, calib))
    return out


def external_truth(folder: Path) -> dict:
    """A pair's truth in cyl-sim's keys (the field pairs write ``center``)."""
    raw = json.loads((folder / "truth.json").read_text())
    return {"centre": raw.get("centre", raw.get("center")), "normal": raw["normal"], "radius": raw["radius"]}


def _ours(result, truth: dict) -> dict:
    """Our answer's record: ok, time, errors against the truth, score, σ, method."""
    ours = {"ok": result.ok, "time_ms": result.time_ms, "error": result.error,
            "stage_ms": result.debug.get("stage_ms", {})}
    if result.ok:
        q = result.quality
        ours.update(errors(result.position, result.normal, truth))
        edges = result.debug["laser"].fit
        ours.update(radius_mm=1000 * abs(result.radius - truth["radius"]),
                    radius_signed_mm=1000 * (result.radius - truth["radius"]), score=q["score"], flags=q["flags"],
                    cameras_mm=None if edges is None or edges.left_right is None
                    else [1000 * v for v in edges.left_right],
                    method=q["method"], part=result.part, part_match=q["part_match"],
                    sigma_mm=1000 * q["centre_sigma_m"], laser_sigma_mm=1000 * q["laser_sigma_m"],
                    laser=errors(result.debug["laser_position"], result.normal, truth),
                    position=[float(v) for v in result.position])
    return ours


@contextlib.contextmanager
def coarse_lines_reversed():
    """The locator with every coarse line's direction reversed: the same lines, sampled from their other end.

    A change that is neither better nor worse by design (the lines' sign is a convention, fixed so that every
    LAPACK build samples alike): how far the figures move under it is their noise floor.
    """
    original = cross.coarse_lines
    cross.coarse_lines = lambda image: [(point, -direction, score) for point, direction, score in original(image)]
    try:
        yield
    finally:
        cross.coarse_lines = original


def measure(rig, scene, truth: dict, left: np.ndarray, right: np.ndarray, cfg: LocatorConfig) -> dict:
    """Ours and both peers on one pair; ours timed on a second run (caches warm), and once reversed."""
    locate(rig, left, right, cfg)
    result = locate(rig, left, right, cfg)
    ours = _ours(result, truth)
    with coarse_lines_reversed():
        reversed_ = _ours(locate(rig, left, right, cfg), truth)
    start = time.perf_counter()
    pw = pointwise(rig, result, truth["radius"]) if result.debug.get("stripes") else None
    rec = {"ours": ours, "reversed": reversed_,
           "pointwise": {"ok": pw is not None, "time_ms": 1000 * (time.perf_counter() - start)}}
    if pw is not None:
        rec["pointwise"].update(errors(pw[0], pw[1], truth))
    z, reach = truth["centre"][2], 0.35 * truth["radius"] + 0.01  # the face's depth span, ±10°+
    sg, sg_ms = sgbm(rig, left, right, (z - reach, z + reach), truth["radius"])
    rec["sgbm"] = {"ok": sg is not None, "time_ms": sg_ms}
    if sg is not None:
        rec["sgbm"].update(errors(sg[0], sg[1], truth))
    return rec


def main() -> int:
    """Render, measure, score and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="every scene of every set (about 20 minutes)")
    full = parser.parse_args().full
    prov = provenance.record(__file__, MEASURES)  # before anything runs: the code this process imported

    def size(name: str, count: int) -> int:
        return count if full else QUICK[name]

    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})  # one core, as the locator's budget is stated
    cv2.setNumThreads(1)
    keep_freed_memory()  # as cyl-locate and the locator node run
    config = load_sim_config()
    rig = config.rig
    renderer = Renderer(rig, config.template.sensor.supersample)
    cfg = LocatorConfig()
    records = []
    rng = np.random.default_rng(20261212)
    for set_name, count, offset, tilt in DEFAULT_SETS:
        for _ in range(size(set_name, count)):
            scene = random_scene(config, rng, seed=len(records) + 1, max_offset=offset, max_tilt_deg=tilt)
            left, right = expose_pair(renderer.render(scene), scene)
            truth = ground_truth(scene, rig)
            rec = {"family": "default", "set": set_name, "part": scene.part.name, "tilt_deg": truth["tilt_deg"],
                   "conditions": [], "offset_mm": 1000 * float(np.linalg.norm(np.array(truth["centre"])
                                                                           - config.nominal_pose().centre)),
                   **measure(rig, scene, truth, left, right, cfg)}
            records.append(rec)
            _progress(rec, len(records))
    for (set_name, count), seed, first in ((RANDOMIZED, 20261217, 5000), (HELD_OUT, 20261223, 90000)):
        rng = np.random.default_rng(seed)
        for k in range(size(set_name, count)):
            drawn = randomized_scene(rng, seed=first + k, table=config.parts)
            scene, scene_rig = drawn.scene, drawn.rig
            left, right = expose_pair(Renderer(scene_rig, scene.sensor.supersample).render(scene), scene)
            truth = ground_truth(scene, scene_rig)
            rec = {"family": "randomized", "set": set_name, "part": scene.part.name, "tilt_deg": truth["tilt_deg"],
                   "conditions": conditions(drawn), "drawn": drawn.drawn, "radius_mm_true": 1000 * scene.part.radius,
                   **measure(scene_rig, scene, truth, left, right, cfg)}
            records.append(rec)
            _progress(rec, len(records))
    for set_name, roots in EXTERNAL:
        for name, folder, calib in external_pairs(roots):
            left, right = (cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED) for side in ("left", "right"))
            truth = external_truth(folder)
            rec = {"family": "external", "set": set_name, "part": name, "conditions": [],
                   **measure(load_stereo_yaml(calib), None, truth, left, right, cfg)}
            records.append(rec)
            _progress(rec, len(records))
    bad = []
    for k, case in enumerate(BAD_CASES * (2 if full else 1)):
        scene = bad_scene(config, case, rng, seed=1000 + k)
        left, right = expose_pair(renderer.render(scene), scene)
        result = locate(rig, left, right, cfg)
        entry = {"case": case, "ok": result.ok, "error": result.error}
        if result.ok:
            entry.update(errors(result.position, result.normal, ground_truth(scene, rig)))
            entry["method"] = result.quality["method"]
        bad.append(entry)
    measured = (prov["commit"] or "unknown")[:7] + ("" if prov["clean"] else " + uncommitted changes")
    provenance.write_json(RESULTS / "locator.json", {"commit": measured, "scenes": records, "bad": bad,
                                                     "provenance": prov})
    write_table(records, bad, prov)
    write_plots(records)
    return 0


def _progress(rec: dict, n: int) -> None:
    o = rec["ours"]
    status = f"{o['method']} {o['radial_mm']:.3f} mm" if o["ok"] else o["error"]
    print(f"[{n:3d}] {rec['set']}: {rec['part']}: ours {status}, {o['time_ms']:.1f} ms", file=sys.stderr)


def _method_table(rows: list[dict]) -> list[str]:
    lines = ["| method | success | plane (mm) | radial centre (mm) | 3-D centre (mm) | normal (deg) | "
             "time (ms) median / p95 |", "|---|---|---|---|---|---|---|"]
    for m in METHODS:
        ok = [r[m] for r in rows if r[m]["ok"]]
        times = [r[m]["time_ms"] for r in rows]
        lines.append(f"| {LABELS[m]} | {len(ok)}/{len(rows)} | {stats([e['plane_mm'] for e in ok])} | "
                     f"{stats([e['radial_mm'] for e in ok])} | {stats([e['centre_mm'] for e in ok])} | "
                     f"{stats([e['normal_deg'] for e in ok])} | "
                     f"{np.median(times):.1f} / {np.percentile(times, 95):.1f} |")
    ours = [r["ours"] for r in rows if r["ours"]["ok"]]
    for method in ("laser", "laser+rim"):
        sub = [o for o in ours if o["method"] == method]
        lines.append(f"| cyl_locator, `{method}` answers | {len(sub)} | {stats([o['plane_mm'] for o in sub])} | "
                     f"{stats([o['radial_mm'] for o in sub])} | {stats([o['centre_mm'] for o in sub])} | "
                     f"{stats([o['normal_deg'] for o in sub])} | |")
    lines.append(f"| cyl_locator, the laser-only centre of every answer | {len(ours)} | | "
                 f"{stats([o['laser']['radial_mm'] for o in ours])} | | | |")
    return lines


def _summary(rows: list[dict]) -> list[str]:
    ours = [r["ours"] for r in rows if r["ours"]["ok"]]
    low = [o for o in ours if o["score"] < 0.5]
    far = [o for o in ours if o["radial_mm"] > 1.0]
    unflagged = [o for o in far if o["score"] >= 0.5 or not o["flags"]]
    z = [o["radial_mm"] / max(o["sigma_mm"], 1e-6) for o in ours]
    lines = ["", f"cyl_locator: radius error {stats([o['radius_mm'] for o in ours])} mm; "
             f"{len(low)} answers scored below 0.5; {len(far)} more than 1 mm off, of which "
             f"{len(unflagged)} with a score of 0.5 or more or no flag; radial error / centre_sigma "
             f"median {np.median(z):.2f}, p95 {np.percentile(z, 95):.2f}" if ours else ""]
    failures = [r["ours"]["error"] for r in rows if not r["ours"]["ok"]]
    return lines + [f"- refused: {f}" for f in failures] + [""]


def _conditions_table(rows: list[dict]) -> list[str]:
    names = sorted({c for r in rows for c in r["conditions"]} | {"part_not_in_table"})
    lines = ["| condition | scenes | success | `laser` n: radial med / p95 / max (mm) | `laser+rim` n: radial "
             "med / p95 / max (mm) | plane max (mm) | normal max (°) | radius med (mm) |",
             "|---|---|---|---|---|---|---|---|"]
    for name in ["all", *names]:
        if name == "all":
            sub = rows
        elif name == "part_not_in_table":
            sub = [r for r in rows if "table_part" not in r["conditions"]]
        else:
            sub = [r for r in rows if name in r["conditions"]]
        ok = [r["ours"] for r in sub if r["ours"]["ok"]]
        cells = []
        for method in ("laser", "laser+rim"):
            m = [o["radial_mm"] for o in ok if o["method"] == method]
            cells.append(f"{len(m)}: {stats(m)}")
        plane = max((o["plane_mm"] for o in ok), default=float("nan"))
        normal = max((o["normal_deg"] for o in ok), default=float("nan"))
        radius = np.median([o["radius_mm"] for o in ok]) if ok else float("nan")
        lines.append(f"| {name} | {len(sub)} | {len(ok)}/{len(sub)} | {cells[0]} | {cells[1]} | {plane:.3f} | "
                     f"{normal:.3f} | {radius:.3f} |")
    return lines


def _targets(rows: list[dict]) -> list[str]:
    ok = [r["ours"] for r in rows if r["ours"]["ok"]]
    radial = np.array([o["radial_mm"] for o in ok])
    got = {"success": len(ok) / len(rows), "plane_max": max(o["plane_mm"] for o in ok),
           "radial_median": float(np.median(radial)), "radial_p95": float(np.percentile(radial, 95)),
           "radial_max": float(radial.max()), "normal_max": max(o["normal_deg"] for o in ok),
           "radius_median": float(np.median([o["radius_mm"] for o in ok]))}
    lines = ["| target | wanted | measured | |", "|---|---|---|---|"]
    for key, want in TARGETS.items():
        met = got[key] >= want if key == "success" else got[key] <= want
        lines.append(f"| {key} | {'≥' if key == 'success' else '≤'} {want} | {got[key]:.3f} | "
                     f"{'met' if met else '**not met**'} |")
    return lines


ISSUE_TARGETS = (  # issue 28's, per set: (label, key, wanted, at least)
    ("answered", "answered", 0.95, True), ("plane max (mm)", "plane_max", 0.05, False),
    ("normal max (°)", "normal_max", 0.2, False), ("radial median (mm)", "radial_median", 0.15, False),
    ("radial p90 (mm)", "radial_p90", 0.5, False), ("answers > 1 mm off scored ≥ 0.5", "far_scored", 0, False),
    ("radius error median (mm)", "radius_median", 0.2, False), ("radius bias (mm)", "radius_bias", 0.1, False),
    (f"`laser` within {SIGMA_COVERAGE:g} σ", "cover_laser", 0.9, True),
    (f"`laser+rim` within {SIGMA_COVERAGE:g} σ", "cover_rim", 0.9, True),
    ("cameras' edge centres agree within 2 σ", "cameras_agree", 0.9, True))


def set_figures(rows: list[dict], which: str = "ours") -> dict:
    """Issue 28's figures of one set of scenes (NaN where nothing was answered); ``which`` run of ours."""
    ok = [r[which] for r in rows if r[which]["ok"]]
    if not ok:
        return {"answered": 0.0}
    radial = np.array([o["radial_mm"] for o in ok])

    def cover(method: str) -> float:
        sub = [o for o in ok if o["method"] == method]
        return float(np.mean([o["radial_mm"] <= SIGMA_COVERAGE * o["sigma_mm"] for o in sub])) if sub else np.nan

    pairs = [o["cameras_mm"] for o in ok if o.get("cameras_mm")]
    return {"answered": len(ok) / len(rows), "plane_max": max(o["plane_mm"] for o in ok),
            "normal_max": max(o["normal_deg"] for o in ok), "radial_median": float(np.median(radial)),
            "radial_p90": float(np.percentile(radial, 90)),
            "far_scored": sum(o["radial_mm"] > 1.0 and o["score"] >= 0.5 for o in ok),
            "radius_median": float(np.median([o["radius_mm"] for o in ok])),
            "radius_bias": abs(float(np.median([o["radius_signed_mm"] for o in ok]))),
            "cover_laser": cover("laser"), "cover_rim": cover("laser+rim"),
            "cameras_agree": float(np.mean([d <= 2 * s for d, s in pairs])) if pairs else np.nan,
            "rim_share": sum(o["method"] == "laser+rim" for o in ok) / len(ok),
            "time_median": float(np.median([o["time_ms"] for o in ok]))}


def _moved_mm(a: dict, b: dict) -> float:
    """How far (mm) an answer moved between two runs: inf when only one answered, 0 when neither did."""
    if a["ok"] and b["ok"]:
        return 1000 * float(np.linalg.norm(np.subtract(a["position"], b["position"])))
    return np.inf if a["ok"] != b["ok"] else 0.0


def _side_by_side(records: list[dict], which: str = "ours") -> list[str]:
    sets = [("development seeds", RANDOMIZED[0]), ("held-out seeds", HELD_OUT[0]),
            *((name, name) for name, _ in EXTERNAL)]
    columns = [(label, [r for r in records if r["set"] == key]) for label, key in sets]
    columns = [(label, rows) for label, rows in columns if rows]
    figures = [set_figures(rows, which) for _, rows in columns]
    lines = ["| target | wanted | " + " | ".join(f"{label} ({len(rows)})" for label, rows in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for label, key, want, at_least in ISSUE_TARGETS:
        cells = []
        for f in figures:
            value = f.get(key, np.nan)
            if value is None or not np.isfinite(value):
                cells.append("–")
                continue
            met = value >= want if at_least else value <= want
            text = f"{value:.0f}" if key == "far_scored" else f"{value:.3f}"
            cells.append(text if met else f"**{text}**")
        lines.append(f"| {label} | {'≥' if at_least else '≤'} {want:g} | " + " | ".join(cells) + " |")
    lines.append("| share answered by `laser+rim` | | " + " | ".join(
        f"{f.get('rim_share', np.nan):.2f}" for f in figures) + " |")
    if which == "ours":
        lines.append("| time per pair, median (ms) | | " + " | ".join(
            f"{f.get('time_median', np.nan):.0f}" for f in figures) + " |")
    else:  # how far each answer moved from the one measured
        moved = [[_moved_mm(r["ours"], r[which]) for r in rows] for _, rows in columns]
        for limit in (0.1, 1.0):
            lines.append(f"| answers moved > {limit:g} mm (or answered in one run only) | | " + " | ".join(
                f"{sum(m > limit for m in ms)}" for ms in moved) + " |")
    return lines


def write_table(records: list[dict], bad: list[dict], prov: dict) -> None:
    """bench/results/locator.md."""
    lines = ["# Locator benchmark", "", *provenance.markdown(prov), "",
             f"One core (the process pinned to one CPU; one OpenCV and one BLAS thread), {platform.machine()}; "
             f"NumPy {np.__version__}, OpenCV {cv2.__version__}, SciPy {scipy.__version__}.", "",
             "Errors against the simulator's ground truth: median / 95th percentile / max. Plane error = distance "
             "along the true normal, radial = in the face plane, centre = 3-D; times per pair. `laser`: the "
             "answer from the stripes alone; `laser+rim`: refined on the face outline.", "",
             "## Issue 28's targets on four sets", "",
             "Development and held-out seeds of the randomised family, and two sets another renderer made (bold: "
             "target not met). Coverage: the share of answers whose radial error is within the stated multiple of "
             "their `centre_sigma_m`; the cameras' agreement: the left-only and right-only laser centres within "
             "twice their combined σ.", "", *_side_by_side(records), "",
             "### The same pairs, every coarse line's direction reversed", "",
             "The coarse lines' sense is a convention (a fixed sign, so every LAPACK build samples alike); "
             "reversed, each line is sampled from its other end. No figure should move with it: how far they do "
             "is the noise floor of the figures above.", "", *_side_by_side(records, "reversed"), ""]
    for family in ("default", "randomized", "external"):
        sets = {"default": [s for s, *_ in DEFAULT_SETS], "randomized": [RANDOMIZED[0], HELD_OUT[0]],
                "external": [name for name, _ in EXTERNAL]}[family]
        for set_name in sets:
            rows = [r for r in records if r["family"] == family and r["set"] == set_name]
            if not rows:
                lines += [f"## {family}: {set_name}: no pairs found", ""]
                continue
            lines += [f"## {family} family: {set_name} ({len(rows)} scenes)", "", *_method_table(rows),
                      *_summary(rows)]
            if family == "randomized":
                lines += ["### Targets", "", *_targets(rows), "", "### Per condition", "",
                          *_conditions_table(rows), ""]
    stage = {k: np.median([r["ours"]["stage_ms"].get(k, 0.0) for r in records]) for k in
             ("checks", "stripes", "plane", "rim", "rim_check")}
    lines += ["Median stage times of cyl_locator (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in stage.items()), "",
              "## Bad cases (default family)", "", "| case | result |", "|---|---|"]
    for b in bad:
        outcome = (f"pose ({b['method']}), centre error {b['centre_mm']:.3f} mm" if b["ok"]
                   else f"ok=false: {b['error']}")
        lines.append(f"| {b['case']} | {outcome} |")
    (RESULTS / "locator.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def write_plots(records: list[dict]) -> None:
    """Radial error histograms per family and method; our errors against pose and against centre_sigma."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, family in zip(axes[:2], ("default", "randomized"), strict=True):
        rows = [r for r in records if r["family"] == family]
        for label, values in (("laser+rim", [r["ours"]["radial_mm"] for r in rows if r["ours"]["ok"]
                                             and r["ours"]["method"] == "laser+rim"]),
                              ("laser", [r["ours"]["radial_mm"] for r in rows if r["ours"]["ok"]
                                         and r["ours"]["method"] == "laser"]),
                              ("peer (a)", [r["pointwise"]["radial_mm"] for r in rows if r["pointwise"]["ok"]])):
            if values:
                ax.hist(np.clip(values, 0, 3), bins=40, range=(0, 3), alpha=0.5, label=label)
        ax.set_xlabel("radial centre error (mm, clipped at 3)")
        ax.set_title(f"{family} family")
        ax.legend()
    ok = [r["ours"] for r in records if r["ours"]["ok"]]
    axes[2].scatter([o["sigma_mm"] for o in ok], [o["radial_mm"] for o in ok], s=8)
    top = max([o["sigma_mm"] for o in ok] + [o["radial_mm"] for o in ok] + [0.1])
    axes[2].plot([0, top], [0, top], "k--", lw=1)
    axes[2].set_xscale("log")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("centre_sigma_m reported (mm)")
    axes[2].set_ylabel("radial error (mm)")
    fig.tight_layout()
    fig.savefig(RESULTS / "locator_error_histograms.png", dpi=80)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    default_ok = [r for r in records if r["family"] == "default" and r["ours"]["ok"]]
    for ax, key in zip(axes, ("tilt_deg", "offset_mm"), strict=True):
        ax.scatter([r[key] for r in default_ok], [r["ours"]["radial_mm"] for r in default_ok], s=10,
                   label="radial centre (mm)")
        ax.scatter([r[key] for r in default_ok], [r["ours"]["normal_deg"] for r in default_ok], s=10,
                   label="normal (deg)")
        ax.set_xlabel(f"{key} (default family)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "locator_error_vs_pose.png", dpi=80)


if __name__ == "__main__":
    sys.exit(main())

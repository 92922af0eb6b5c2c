"""cyl-locate --bag against cyl-locate --dir on the same pairs: throughput per storage format. ``make bench``.

20 simulator pairs as PNG folders and as rosbag2 recordings (MCAP and sqlite3, raw Image and PNG
CompressedImage, written by rosbags); each run is a whole cyl-locate process (start-up included), three
times, median. One OpenCV / BLAS thread. Writes bench/results/bag_replay.md and bag_replay.json (the rows
under ``"inputs"``).
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cyl_locator.sim.bag_writer import write_bag

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/bag_replay.py", "cyl_locator/compiled.py", "cyl_locator/heap.py",
            "cyl_locator/cli/locate.py", "cyl_locator/cli/arguments.py",
            "cyl_locator/cli/sim.py", "cyl_locator/capture/", "cyl_locator/locate/", "cyl_locator/calibration/",
            "cyl_locator/image_io.py", "cyl_locator/parts.py", "cyl_locator/sim/bag_writer.py",
            "cyl_locator/sim/__init__.py", "cyl_locator/sim/render.py", "cyl_locator/sim/scene.py",
            "cyl_locator/sim/scenarios.py", "cyl_locator/sim/laser.py", "cyl_locator/sim/geometry.py",
            "cyl_locator/sim/texture.py", "cyl_locator/sim/truth.py", "cyl_locator/recognition/part_model.py",
            "config/parts.yaml", "config/sim.yaml", "config/stereo.yaml")
BIN = Path(sys.executable).parent
RESULTS = Path(__file__).parent / "results"
PAIRS, REPEATS = 20, 3


def timed(args: list[str]) -> tuple[float, list[dict]]:
    """Median wall time of the cyl-locate run (s) and its JSON lines."""
    times, lines = [], []
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    for _ in range(REPEATS):
        start = time.perf_counter()
        done = subprocess.run([str(BIN / "cyl-locate"), *args], capture_output=True, text=True, env=env, check=False)
        times.append(time.perf_counter() - start)
        lines = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    return statistics.median(times), lines


def main() -> int:
    """Run every input, write the table."""
    prov = provenance.record(__file__, MEASURES)
    with tempfile.TemporaryDirectory(prefix="cyl_bag_bench_") as tmp:
        work = Path(tmp)
        subprocess.run([str(BIN / "cyl-sim"), "--out", str(work / "sim"), "--n", str(PAIRS), "--seed", "21"],
                       check=True, capture_output=True)
        calib = str(work / "sim" / "stereo.yaml")
        rows = []
        base, reference = timed(["--calib", calib, "--dir", str(work / "sim")])
        rows.append({"input": "--dir (PNG files)", "seconds": base, "pairs": len(reference),
                     "ok": sum(r["ok"] for r in reference)})
        for storage in ("mcap", "sqlite3"):
            for fmt in (None, "png"):
                bag = write_bag(work / f"{storage}_{fmt}", work / "sim", storage, fmt)
                topics = [] if fmt is None else ["--left-topic", "/stereo/left/image_raw/compressed", "--right-topic",
                                                 "/stereo/right/image_raw/compressed"]
                seconds, lines = timed(["--bag", str(bag), *topics])
                same = all(abs(a - b) < 1e-9 for got, want in zip(lines, reference, strict=True)
                           for a, b in zip(got.get("position", []), want.get("position", []), strict=True))
                rows.append({"input": f"--bag {storage}, {'Image' if fmt is None else 'CompressedImage (PNG)'}",
                             "seconds": seconds, "pairs": len(lines), "ok": sum(r["ok"] for r in lines),
                             "same_poses": same, "bag_mb": sum(f.stat().st_size for f in bag.iterdir()) / 2**20})
    lines = ["# cyl-locate --bag against --dir", "", *provenance.markdown(prov), "",
             f"`python bench/bag_replay.py`: {PAIRS} simulator pairs, each run a whole cyl-locate process (start-up "
             f"included), median of {REPEATS}; one BLAS thread.", "",
             "| input | pairs | located | same poses as --dir (1e-9 m) | bag MB | time s | per pair ms | vs --dir |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        per_pair_ms = 1000 * r["seconds"] / max(r["pairs"], 1)
        lines.append(f"| {r['input']} | {r['pairs']} | {r['ok']} | {'yes' if r.get('same_poses', True) else 'NO'} | "
                     f"{r.get('bag_mb', 0):.0f} | {r['seconds']:.2f} | {per_pair_ms:.0f} | "
                     f"{100 * (r['seconds'] / base - 1):+.1f} % |")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bag_replay.md").write_text("\n".join(lines) + "\n")
    provenance.write_json(RESULTS / "bag_replay.json", {"inputs": rows, "provenance": prov})
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

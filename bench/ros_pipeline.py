"""ROS pipeline benchmark: camera_driver (files source, 10 and 30 Hz, 1280x960) -> locator -> a subscriber process.

A run per rate. Measures end-to-end latency (capture stamp -> pose received here), pairs measured vs published, and CPU
and memory of both nodes at the start and the end of a 60 s run. Run by ``make bench``; writes
bench/results/ros_pipeline.md, ros_pipeline.json and ros_pipeline.png. All traffic stays on loopback
in a domain of its own.
"""

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(REPO / "config" / "fastdds_localhost.xml")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import CameraInfo  # noqa: E402
from std_msgs.msg import String  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import provenance  # noqa: E402

MEASURES = ("bench/ros_pipeline.py", "cyl_locator/compiled.py", "cyl_locator/heap.py",
            "cyl_locator/nodes/__init__.py", "cyl_locator/nodes/camera_driver.py",
            "cyl_locator/nodes/locator.py", "cyl_locator/nodes/camera_info_topics.py",
            "cyl_locator/nodes/image_encoding.py", "cyl_locator/nodes/measuring_node.py",
            "cyl_locator/nodes/messages.py", "cyl_locator/nodes/pair_worker.py", "cyl_locator/nodes/parameters.py",
            "cyl_locator/nodes/rig_parameters.py", "cyl_locator/nodes/runner.py", "cyl_locator/nodes/typed.py",
            "cyl_locator/capture/", "cyl_locator/locate/", "cyl_locator/calibration/", "cyl_locator/parts.py",
            "cyl_locator/parameter_spec.py", "cyl_locator/image_io.py", "cyl_locator/cli/sim.py",
            "cyl_locator/sim/__init__.py", "cyl_locator/sim/camera_source.py", "cyl_locator/sim/render.py",
            "cyl_locator/sim/scene.py", "cyl_locator/sim/scenarios.py", "cyl_locator/sim/laser.py",
            "cyl_locator/sim/geometry.py", "cyl_locator/sim/texture.py", "cyl_locator/sim/truth.py",
            "cyl_locator/recognition/part_model.py", "cyl_locator_interfaces/", "config/fastdds_localhost.xml",
            "config/parts.yaml", "config/sim.yaml", "config/stereo.yaml")
RESULTS = Path(__file__).parent / "results"
BIN = Path(sys.executable).parent
RATES_HZ, DURATION_S, WARMUP_S, SCENES = (10.0, 30.0), 60.0, 8.0, 10  # the first rate's record is the file's top level
TICK = os.sysconf("SC_CLK_TCK")


def proc_sample(pid: int) -> tuple[float, float]:
    """(CPU seconds used so far, resident memory MiB) of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / TICK
    rss_kb = next(int(line.split()[1]) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                  if line.startswith("VmRSS:"))
    return cpu, rss_kb / 1024


def run(work: Path, rate_hz: float) -> tuple[dict, dict]:
    """Run the graph at ``rate_hz`` on the pairs in ``work``: (the record, the series for the plots)."""
    ns = "/bench"
    common = ["--ros-args", "-r", f"__ns:={ns}"]
    driver = subprocess.Popen([BIN / "camera_driver", *common, "-p", "source:=files", "-p", f"files_dir:={work}",
                               "-p", f"rate_hz:={rate_hz}", "-p", f"calibration_file:={work / 'stereo.yaml'}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    locator = subprocess.Popen([BIN / "locator", *common, "-p", f"calibration_file:={work / 'stereo.yaml'}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    rclpy.init()
    node = Node("ros_pipeline_bench")
    latency, captures, results, diags = [], [], [], []
    node.create_subscription(PoseStamped, f"{ns}/locator/pose", lambda m: latency.append(
        (time.time(), (time.time_ns() - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)) / 1e6)), 50)
    node.create_subscription(CameraInfo, f"{ns}/left/camera_info", lambda m: captures.append(time.time()), 50)
    node.create_subscription(String, f"{ns}/locator/result",
                             lambda m: results.append((time.time(), json.loads(m.data))), 50)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.append((time.time(), m)), 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    samples = []
    start = time.time()
    try:
        while time.time() - start < WARMUP_S + DURATION_S:
            executor.spin_once(timeout_sec=0.05)
            if not samples or time.time() - samples[-1][0] >= 1.0:
                samples.append((time.time(), proc_sample(driver.pid), proc_sample(locator.pid)))
            assert driver.poll() is None and locator.poll() is None, "a node exited during the benchmark"
    finally:
        for proc in (driver, locator):
            proc.terminate()
            proc.wait(timeout=20)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()

    t0 = start + WARMUP_S
    lat = np.array([v for t, v in latency if t >= t0])
    published = sum(1 for t in captures if t >= t0)
    measured = sum(1 for t, _ in latency if t >= t0)
    window_results = [r for t, r in results if t >= t0]
    failures = [r["error"] for r in window_results if not r["ok"]]

    def drops(diag: DiagnosticArray) -> int:
        values = {kv.key: kv.value for s in diag.status if "locator" in s.name for kv in s.values}
        return sum(int(values[k]) for k in ("dropped_stale", "dropped_unpaired", "dropped_busy"))

    at_start = next(m for t, m in diags if t >= t0)
    lost = drops(diags[-1][1]) - drops(at_start)
    window = [s for s in samples if s[0] >= t0]
    first, last = window[:10], window[-10:]

    def cpu_percent(part: list, k: int) -> float:
        return 100 * (part[-1][k][0] - part[0][k][0]) / (part[-1][0] - part[0][0])

    record = {
        "rate_hz": rate_hz, "duration_s": DURATION_S, "published": published, "poses": measured,
        "measured": len(window_results), "lost": lost,
        "failures": len(failures), "failure_reasons": sorted(set(failures)),
        "pipeline_ms": {"median": float(np.median([r["time_ms"] for r in window_results])),
                        "p95": float(np.percentile([r["time_ms"] for r in window_results], 95))},
        "latency_ms": {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)), "max": float(lat.max())},
        "driver": {"cpu_percent_start": cpu_percent(first, 1), "cpu_percent_end": cpu_percent(last, 1),
                   "rss_mib_start": first[0][1][1], "rss_mib_end": last[-1][1][1]},
        "locator": {"cpu_percent_start": cpu_percent(first, 2), "cpu_percent_end": cpu_percent(last, 2),
                    "rss_mib_start": first[0][2][1], "rss_mib_end": last[-1][2][1]},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    record["locator_diagnostics_at_end"] = {kv.key: kv.value for _, d in diags[-1:] for s in d.status
                                            if "locator" in s.name for kv in s.values}
    series = {"latency": lat, "times": np.array([t for t, _ in latency if t >= t0]) - t0,
              "samples": samples, "t0": t0}
    return record, series


def table(records: list[dict]) -> list[str]:
    """The Markdown table of the runs, a column per rate."""
    def row(label: str, cell) -> str:
        return f"| {label} | " + " | ".join(cell(r) for r in records) + " |"

    lines = ["| measure | " + " | ".join(f"{r['rate_hz']:.0f} Hz" for r in records) + " |",
             "|---|" + "---|" * len(records),
             row("pairs published / measured / lost (dropped by the locator)",
                 lambda r: f"{r['published']} / {r['measured']} / {r['lost']}"),
             row("poses received", lambda r: f"{r['poses']}"),
             row("failed measurements (the scenes' own failures)", lambda r: f"{r['failures']}"),
             row("pipeline time in the node (ms) median / p95",
                 lambda r: f"{r['pipeline_ms']['median']:.1f} / {r['pipeline_ms']['p95']:.1f}"),
             row("latency capture stamp -> pose received (ms) median / p95 / max",
                 lambda r: f"{r['latency_ms']['median']:.1f} / {r['latency_ms']['p95']:.1f} / "
                           f"{r['latency_ms']['max']:.1f}")]
    for name in ("driver", "locator"):
        lines.append(row(f"{name} CPU % (first / last 10 s)",
                         lambda r, n=name: f"{r[n]['cpu_percent_start']:.0f} / {r[n]['cpu_percent_end']:.0f}"))
        lines.append(row(f"{name} resident memory MiB (start / end)",
                         lambda r, n=name: f"{r[n]['rss_mib_start']:.1f} / {r[n]['rss_mib_end']:.1f}"))
    return lines


def main() -> int:
    """Render the pairs, run the graph at each rate, measure, write the results."""
    prov = provenance.record(__file__, MEASURES)
    work = Path(tempfile.mkdtemp(prefix="cyl_ros_bench_"))
    subprocess.run([BIN / "cyl-sim", "--out", str(work), "--n", str(SCENES), "--seed", "5"], check=True,
                   stdout=subprocess.DEVNULL)
    runs = [run(work, rate) for rate in RATES_HZ]
    records = [r for r, _ in runs]
    record = {**records[0], "at_other_rates": records[1:], "provenance": prov}
    provenance.write_json(RESULTS / "ros_pipeline.json", record, indent=2)
    lines = [
        "# ROS pipeline benchmark", "", *provenance.markdown(prov), "",
        f"camera_driver (files source, {SCENES} pre-rendered 1280x960 pairs looped) at "
        f"{' and '.join(f'{r:.0f}' for r in RATES_HZ)} Hz (a run each) -> locator (continuous) -> a subscriber "
        f"process, {DURATION_S:.0f} s after {WARMUP_S:.0f} s warm-up; {record['machine']}; Fast DDS with "
        "config/fastdds_localhost.xml.", "", *table(records), ""]
    for r in records:
        lines += [f"Locator diagnostics at the end of the {r['rate_hz']:.0f} Hz run: "
                  + ", ".join(f"{k}={v}" for k, v in r["locator_diagnostics_at_end"].items()), ""]
    (RESULTS / "ros_pipeline.md").write_text("\n".join(lines))

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for r, series in runs:
        label = f"{r['rate_hz']:.0f} Hz"
        axes[0].hist(series["latency"], bins=40, alpha=0.6, label=label)
        axes[1].plot(series["times"], series["latency"], ".", ms=2, label=label)
        st = np.array([s[0] for s in series["samples"]]) - series["t0"]
        axes[2].plot(st, [s[1][1] for s in series["samples"]], label=f"camera_driver, {label}")
        axes[2].plot(st, [s[2][1] for s in series["samples"]], label=f"locator, {label}")
    axes[0].set(xlabel="latency (ms)", ylabel="poses", title="capture stamp -> pose received")
    axes[1].set(xlabel="time (s)", ylabel="latency (ms)", title="latency over the run")
    axes[2].set(xlabel="time (s)", ylabel="resident memory (MiB)", title="memory")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "ros_pipeline.png", dpi=90)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

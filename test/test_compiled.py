"""The locator's compiled kernels: the warm-up compiles every argument type a measurement passes them."""

import subprocess
import sys
from pathlib import Path

import cv2

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.compiled import MODULES, kernels
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate, warm_up
from cyl_locator.sim.render import expose_pair

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).parents[1]


def compiled_types() -> dict[str, int]:
    return {kernel.__qualname__: len(kernel.signatures) for kernel, _ in kernels()}


def test_the_warm_up_leaves_a_measurement_nothing_to_compile(sim_config, renderer):
    """After :func:`warm_up` no kernel compiles for new argument types while pairs of three renderers are measured
    (each would cost a measurement about a second): a simulated bobbin, a field pair, a Mitsuba pair with a bore."""
    warm_up()
    declared = {kernel.__qualname__: len(signatures) for kernel, signatures in kernels()}
    before = compiled_types()  # earlier tests in this process may have compiled other types too
    assert all(before[name] >= count for name, count in declared.items()), (before, declared)
    scene = sim_config.scene("bobbin", seed=3)
    pairs = [(sim_config.rig, *expose_pair(renderer.render(scene), scene))]
    for folder in (DATA / "field" / "field_a" / "good_004", DATA / "mitsuba" / "scene_000"):
        calib = folder / "stereo.yaml" if (folder / "stereo.yaml").exists() else folder.parent / "stereo.yaml"
        pairs.append((load_stereo_yaml(calib), *(cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED)
                                                 for side in ("left", "right"))))
    results = [locate(rig, left, right, LocatorConfig()) for rig, left, right in pairs]
    assert all(r.ok and r.quality["method"] == "laser+rim" for r in results[:2]), [r.error for r in results]
    assert compiled_types() == before


def test_the_warm_up_knows_every_module_with_kernels():
    sources = (ROOT / "cyl_locator").rglob("*.py")
    with_kernels = {".".join(path.relative_to(ROOT).with_suffix("").parts)
                    for path in sources if "\n@kernel(" in path.read_text(encoding="utf-8")}
    assert with_kernels == set(MODULES)


def test_processes_that_never_locate_do_not_load_numba():
    """The grasp node and a camera driver load the calibration but distort no point: no numba, no LLVM."""
    script = ("import sys\n"
              "import cyl_locator.nodes.camera_driver, cyl_locator.nodes.grasp\n"
              "from cyl_locator.calibration import load_stereo_yaml\n"
              f"load_stereo_yaml({str(ROOT / 'config' / 'stereo.yaml')!r})\n"
              "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite')))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout

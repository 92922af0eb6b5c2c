"""Debug overlay: stripes, fitted lines, edge points and the fitted rim drawn on both images."""

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.locate.circle import plane_basis
from cyl_locator.locate.pipeline import LocateResult, gray8

COLOURS = {"stripe": (0, 255, 255), "line": (255, 128, 0), "edge": (0, 0, 255), "rim": (0, 255, 0),
           "fit": (255, 0, 255)}


def _bgr(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(gray8(image), cv2.COLOR_GRAY2BGR)


def draw(rig: StereoRig, left: np.ndarray, right: np.ndarray, result: LocateResult) -> np.ndarray:
    """Left and right overlays side by side (BGR), with the result or the failure reason written on top.

    The images may be mono or BGR, 8 or 16 bit (drawn on their 8-bit grey version).
    """
    panels = []
    dbg = result.debug
    for side, image in (("left", left), ("right", right)):
        canvas = _bgr(image)
        cam = rig.camera(side)
        for stripe in dbg.get("stripes", {}).get(side, []):
            for u, v in stripe.pixels.astype(int):
                cv2.circle(canvas, (u, v), 1, COLOURS["stripe"], -1)
            span = np.linspace(-1, 1, 50)[:, None] * 0.6
            px = cam.pixels(stripe.line.point + span * stripe.line.direction)
            cv2.polylines(canvas, [np.round(px).astype(np.int32)], False, COLOURS["line"], 1, cv2.LINE_AA)
            for u, v in np.round(stripe.ends).astype(int):
                cv2.drawMarker(canvas, (u, v), COLOURS["edge"], cv2.MARKER_CROSS, 14, 2)
        for samples in dbg.get("rim", []):
            if samples.side == side:
                for u, v in np.round(samples.pixels).astype(int):
                    cv2.circle(canvas, (u, v), 1, COLOURS["rim"], -1)
        if result.ok:
            basis = plane_basis(result.normal)
            a = np.linspace(0, 2 * np.pi, 180)
            ring = result.position + result.radius * (np.cos(a)[:, None] * basis[0] + np.sin(a)[:, None] * basis[1])
            cv2.polylines(canvas, [np.round(rig.project(side, ring)).astype(np.int32)], True, COLOURS["fit"], 1,
                          cv2.LINE_AA)
            tip = rig.project(side, np.stack([result.position, result.position + 0.03 * result.normal]))
            cv2.arrowedLine(canvas, tuple(np.round(tip[0]).astype(int)), tuple(np.round(tip[1]).astype(int)),
                            COLOURS["fit"], 2, cv2.LINE_AA)
        panels.append(canvas)
    out = np.hstack(panels)
    if result.ok:
        x, y, z = 1000 * result.position
        name = result.part or f"R {1000 * result.radius:.1f} mm, not in the table"
        text = (f"{name}: centre ({x:.2f}, {y:.2f}, {z:.2f}) mm  {result.quality.get('method', '')}  "
                f"{result.time_ms:.1f} ms")
    else:
        text = f"FAILED: {result.error}"
    cv2.putText(out, text, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, text, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 1, cv2.LINE_AA)
    return out

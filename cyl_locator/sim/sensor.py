"""The camera sensor of the simple renderers (boards, tabletop scenes): lens blur, shot and read noise, 8 bits."""

import cv2
import numpy as np


def expose_radiance(radiance: np.ndarray, rng: np.random.Generator, exposure: float = 0.6,
                    blur_sigma_px: float = 0.6, full_well_e: float = 10000.0, read_noise_e: float = 8.0) -> np.ndarray:
    """8-bit image of a radiance map (1.0 = white at full exposure): blur, electrons, noise, quantisation."""
    blurred = cv2.GaussianBlur(radiance, (0, 0), blur_sigma_px) if blur_sigma_px > 0 else radiance
    electrons = exposure * blurred * full_well_e
    noisy = electrons + rng.standard_normal(electrons.shape) * np.sqrt(np.maximum(electrons, 0.0) + read_noise_e**2)
    return np.clip(np.rint(noisy * 255.0 / full_well_e), 0, 255).astype(np.uint8)

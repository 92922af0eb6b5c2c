"""Procedural textures attached to surface coordinates, so both cameras see the same texture."""

from functools import lru_cache

import numpy as np

_PERIOD = 256


@lru_cache(maxsize=64)
def _lattice(seed: int) -> np.ndarray:
    """Uniform random values on a periodic 256 x 256 lattice (one table per seed), flattened."""
    return np.random.default_rng([seed, 5]).random((_PERIOD + 1, _PERIOD + 1)).ravel()


def value_noise(u: np.ndarray, v: np.ndarray, seed: int) -> np.ndarray:
    """Smooth noise in [0, 1] with unit lattice spacing in (u, v); periodic every 256 cells."""
    table = _lattice(seed)
    fu_floor, fv_floor = np.floor(u), np.floor(v)
    fu, fv = u - fu_floor, v - fv_floor
    corner = (fu_floor.astype(np.int64) % _PERIOD) * (_PERIOD + 1) + fv_floor.astype(np.int64) % _PERIOD
    su, sv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    a, b = table.take(corner), table.take(corner + _PERIOD + 1)
    c, d = table.take(corner + 1), table.take(corner + _PERIOD + 2)
    return (a + (b - a) * su) * (1 - sv) + (c + (d - c) * su) * sv


def fractal_noise(u: np.ndarray, v: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Sum of value-noise octaves (each half the size, half the amplitude), in [0, 1]."""
    total, amplitude, norm = np.zeros(np.shape(u)), 1.0, 0.0
    for k in range(octaves):
        scale = 2.0**k
        total += amplitude * value_noise(u * scale, v * scale, seed + 101 * k)
        norm += amplitude
        amplitude *= 0.5
    return total / norm


def band_limited_rings(radius: np.ndarray, period: float, phase: float, footprint: np.ndarray) -> np.ndarray:
    """Sin of concentric rings, attenuated where the pixel footprint (m) cannot resolve the period."""
    attenuation = np.exp(-0.5 * (2 * np.pi * footprint / period) ** 2)
    return attenuation * np.sin(2 * np.pi * radius / period + phase)

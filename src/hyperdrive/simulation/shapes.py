"""Geometric primitives of the procedural scenes: smooth random fields, rotated rectangles, wavy ellipses.

All coordinates are continuous native RGB pixels, (x, y) = (col, row) [pixels].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Ellipse", "NoiseField", "RotatedRect"]

_Array = NDArray[np.float64]


@dataclass(frozen=True)
class NoiseField:
    """Smooth random field: a sum of plane waves, evaluable at any point, unit variance.

    Attributes
    ----------
    kx, ky : (n,) ndarray
        Wave vectors [rad / pixel].
    phase : (n,) ndarray
        Phases [rad].
    """

    kx: _Array = field(repr=False)
    ky: _Array = field(repr=False)
    phase: _Array = field(repr=False)

    @classmethod
    def random(cls, rng: np.random.Generator, *, wavelength_px: tuple[float, float], n_terms: int = 6) -> NoiseField:
        """Draw a field whose waves have wavelengths in ``wavelength_px`` [native RGB pixels]."""
        wavelength = rng.uniform(*wavelength_px, size=n_terms)
        angle = rng.uniform(0.0, np.pi, size=n_terms)
        k = 2.0 * np.pi / wavelength
        return cls(k * np.cos(angle), k * np.sin(angle), rng.uniform(0.0, 2.0 * np.pi, size=n_terms))

    def __call__(self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
        # float32: SIMD sine is ~9× faster; phases stay accurate to 1e-4 rad over the scene
        xf, yf = np.asarray(x, dtype=np.float32), np.asarray(y, dtype=np.float32)
        out = np.zeros(np.broadcast(xf, yf).shape, dtype=np.float32)
        for kx, ky, ph in zip(self.kx, self.ky, self.phase, strict=True):
            out += np.sin(np.float32(kx) * xf + np.float32(ky) * yf + np.float32(ph))
        return np.asarray(out * np.float32(np.sqrt(2.0 / max(len(self.kx), 1))))


@dataclass(frozen=True)
class RotatedRect:
    """A rectangle of half-sizes ``half_w`` × ``half_h`` [pixels] around (cx, cy), rotated by ``angle_deg``."""

    cx: float
    cy: float
    half_w: float
    half_h: float
    angle_deg: float = 0.0

    def local(self, x: _Array, y: _Array) -> tuple[_Array, _Array]:
        """Coordinates in the rectangle's frame, in units of its half-sizes (inside: both in [-1, 1])."""
        a = np.deg2rad(self.angle_deg)
        dx, dy = x - self.cx, y - self.cy
        u = (np.cos(a) * dx + np.sin(a) * dy) / self.half_w
        v = (-np.sin(a) * dx + np.cos(a) * dy) / self.half_h
        return u, v

    def contains(self, x: _Array, y: _Array) -> NDArray[np.bool_]:
        u, v = self.local(x, y)
        return np.asarray((np.abs(u) <= 1.0) & (np.abs(v) <= 1.0))

    @property
    def radius(self) -> float:
        """Radius of the circumscribed circle [pixels]."""
        return float(np.hypot(self.half_w, self.half_h))


@dataclass(frozen=True)
class Ellipse:
    """An ellipse with a wavy outline (``wobble``: relative amplitude of a 3-lobed ripple)."""

    cx: float
    cy: float
    rx: float
    ry: float
    angle_deg: float = 0.0
    wobble: float = 0.0
    wobble_phase: float = 0.0

    def contains(self, x: _Array, y: _Array) -> NDArray[np.bool_]:
        a = np.deg2rad(self.angle_deg)
        dx, dy = x - self.cx, y - self.cy
        u = (np.cos(a) * dx + np.sin(a) * dy) / self.rx
        v = (-np.sin(a) * dx + np.cos(a) * dy) / self.ry
        r = 1.0 + self.wobble * np.sin(3.0 * np.arctan2(v, u) + self.wobble_phase)
        return np.asarray(u * u + v * v <= r * r)

"""Output cubes for the registered VIS–SWIR cube of each capture, recycled where that is safe.

A full registered cube is 1012×1666×33 float32 = 222 MB. Allocating a new one per capture costs
page faults on all of it, which is most of the difference between ~10 and ~13 captures/s. Two
policies:

* ``ring=N`` (``Calibrator(registered_buffers=N)``): N cubes used in turn. A result's cube is
  overwritten N captures later, whether or not the caller still holds it.
* ``ring=0`` (the default): **safe recycling**. A cube is reused only when nothing outside the
  pool references it any more: no result, no view and no copy of its base array. Otherwise a new
  cube is allocated. Results the caller keeps are never overwritten. Once the caller drops them,
  their memory is written again instead of being returned to the OS and faulted in anew.

Both hand out band-sequential cubes (a ``(rows, cols, bands)`` view of a ``(bands, rows, cols)``
array), the layout a hyperdrive :class:`~hyperdrive.registration.Registrar` writes with ``out=``.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import NDArray

__all__ = ["AUTO_POOL", "CubePool"]

#: cubes kept for safe recycling (enough for a background worker and two results in flight)
AUTO_POOL = 3


class CubePool:
    """Registered-cube buffers of one shape.

    Parameters
    ----------
    ring : int
        0: safe recycling (see module docstring); N > 0: a ring of N cubes [cubes].
    """

    def __init__(self, ring: int = 0) -> None:
        self.ring = int(ring)
        self._bases: list[NDArray[np.float32]] = []
        self._shape: tuple[int, int, int] | None = None
        self._next = 0
        self._free_refs: int | None = None
        #: cubes handed out again instead of allocated (safe recycling)
        self.reused = 0

    def _refs(self, i: int) -> int:
        # measured the same way every time, so interpreter details (borrowed references) cancel out
        return sys.getrefcount(self._bases[i])

    def get(self, shape: tuple[int, int, int]) -> NDArray[np.float32]:
        """A ``(rows, cols, bands)`` float32 cube to register into (contents undefined)."""
        rows, cols, bands = (int(v) for v in shape)
        if self._shape != (rows, cols, bands):  # a new registrar geometry: start over
            self._bases, self._shape, self._next, self._free_refs = [], (rows, cols, bands), 0, None
        if self.ring > 0:
            if len(self._bases) < self.ring:
                self._bases.append(np.empty((bands, rows, cols), dtype=np.float32))
                return np.moveaxis(self._bases[-1], 0, 2)
            base = self._bases[self._next]
            self._next = (self._next + 1) % self.ring
            return np.moveaxis(base, 0, 2)
        for i in range(len(self._bases)):
            if self._refs(i) == self._free_refs:
                self.reused += 1
                return np.moveaxis(self._bases[i], 0, 2)
        if len(self._bases) < AUTO_POOL:
            self._bases.append(np.empty((bands, rows, cols), dtype=np.float32))
            if self._free_refs is None:
                self._free_refs = self._refs(len(self._bases) - 1)
            return np.moveaxis(self._bases[-1], 0, 2)
        return np.moveaxis(np.empty((bands, rows, cols), dtype=np.float32), 0, 2)

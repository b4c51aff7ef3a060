"""Terrain maps of the streaming calibrator: normalized differences (eqs. 15, 17) and Otsu masks.

Two ways to get registered maps (:class:`TerrainMaps`):

* on the registered VIS–SWIR cube (``register_cube=True``): each index from the registered bands;
* from the native cubes (``register_cube=False``): each index is computed on the camera whose
  bands cover it (NDVI on VNIR, SMC on SWIR) at native resolution, and only those maps are
  registered into the RGB crop — a few planes instead of 33, which is what makes the rate.
  Interpolating an index instead of its bands differs at sharp edges only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hyperdrive.errors import ConfigurationError
from hyperdrive.terrain.indices import INDICES, normalized_difference
from hyperdrive.terrain.segmentation import split_above

__all__ = ["INDEX_BAND_TOLERANCE_NM", "OTSU_MASKS", "TerrainMaps"]

#: an index is computed only where the cube has bands within this distance of both wavelengths [nm]
INDEX_BAND_TOLERANCE_NM = 30.0

#: index name (of :data:`hyperdrive.terrain.indices.INDICES`) → name of its Otsu mask in the maps
#: (vegetation above the NDVI threshold, paper Section VII-A)
OTSU_MASKS: dict[str, str] = {"ndvi": "vegetation"}


def _index(cube: NDArray[np.float32], wl: NDArray[np.float64], name: str) -> NDArray[np.float32]:
    """The library's normalized difference (eqs. 15, 17) of index ``name`` on ``cube``."""
    idx = INDICES[name]
    return normalized_difference(cube, wl, idx.band_a_nm, idx.band_b_nm, max_distance_nm=INDEX_BAND_TOLERANCE_NM).map


def _covers(wl: NDArray[np.float64], name: str) -> bool:
    """Whether ``wl`` [nm] has bands within :data:`INDEX_BAND_TOLERANCE_NM` of both of the index's wavelengths."""
    idx = INDICES[name]
    far = max(np.abs(wl - idx.band_a_nm).min(), np.abs(wl - idx.band_b_nm).min())
    return bool(far <= INDEX_BAND_TOLERANCE_NM)


class TerrainMaps:
    """Compute the streaming terrain maps on a registered cube or from native cubes.

    Parameters
    ----------
    indices : sequence of str
        Names of :data:`hyperdrive.terrain.indices.INDICES`; those of :data:`OTSU_MASKS` also give
        their Otsu mask.
    """

    def __init__(self, indices: Sequence[str]) -> None:
        unknown = [i for i in indices if i not in INDICES]
        if unknown:
            raise ConfigurationError(f"unknown terrain indices {unknown}; choose from {sorted(INDICES)}")
        self.indices = tuple(indices)
        self._map_registrars: dict[tuple[int, int], Any] = {}

    def on_cube(self, cube: NDArray[np.float32], wl: NDArray[np.float64], *, prefix: str) -> dict[str, NDArray[Any]]:
        """Maps of one cube (rows, cols, bands) with band wavelengths ``wl`` [nm]; keys ``prefix + name``."""
        out: dict[str, NDArray[Any]] = {}
        for name in self.indices:
            if not _covers(wl, name):
                continue
            values = _index(cube, wl, name)
            out[prefix + name] = values
            if name in OTSU_MASKS:
                out[prefix + OTSU_MASKS[name]] = split_above(values)[1]
        return out

    def registered_from_native(
        self, cubes: dict[str, NDArray[np.float32]], wl: dict[str, NDArray[np.float64]], registrar: Any
    ) -> dict[str, NDArray[Any]]:
        """Indices on the native VNIR/SWIR cubes, then only the index maps registered (``registrar``'s warp).

        Parameters
        ----------
        cubes, wl : dict camera → cube (rows, cols, bands) / wavelengths [nm]
            ``"vnir"`` and ``"swir"``.
        registrar : hyperdrive.registration.Registrar
            The full-cube registrar; a two-camera map registrar with its homographies, sizes, kernel
            and output scale is derived from it once (same crop box).

        Returns
        -------
        dict name → (rows, cols) map in the registered crop (index values and boolean masks).
        """
        native: dict[str, list[tuple[str, NDArray[np.float32]]]] = {"vnir": [], "swir": []}
        for name in self.indices:
            cam = next((c for c in ("vnir", "swir") if _covers(wl[c], name)), None)
            if cam is not None:  # an index across both cameras needs the registered cube
                native[cam].append((name, _index(cubes[cam], wl[cam], name)))
        nv, ns = len(native["vnir"]), len(native["swir"])
        if nv + ns == 0:
            return {}
        reg = self._map_registrar(registrar, max(nv, 1), max(ns, 1))

        def stack(cam: str, n: int) -> NDArray[np.float32]:
            shape = cubes[cam].shape[:2]
            if not native[cam]:
                return np.zeros((*shape, n), dtype=np.float32)
            return np.stack([m for _, m in native[cam]], axis=2)

        res = reg(stack("vnir", max(nv, 1)), stack("swir", max(ns, 1)))
        out: dict[str, NDArray[Any]] = {}
        planes = [res.cube[..., k] for k in range(res.cube.shape[2])]
        for k, (name, _) in enumerate(native["vnir"]):
            out[name] = planes[k]
        for k, (name, _) in enumerate(native["swir"]):
            out[name] = planes[max(nv, 1) + k]
        for name in list(out):
            if name in OTSU_MASKS:
                out[OTSU_MASKS[name]] = split_above(out[name])[1]
        return out

    def _map_registrar(self, registrar: Any, nv: int, ns: int) -> Any:
        key = (nv, ns)
        reg = self._map_registrars.get(key)
        if reg is None:
            from hyperdrive.registration.warp import Registrar

            need = ("vnir_shape", "swir_shape", "rgb_shape", "h_vnir", "h_swir", "interpolation")
            if not all(hasattr(registrar, n) for n in need):
                raise ConfigurationError(
                    "register_cube=False needs a hyperdrive.registration.Registrar (its homographies and sizes) "
                    "to register the index maps; pass one, or use register_cube=True with a custom registrar"
                )
            reg = Registrar(
                registrar.vnir_shape,
                registrar.swir_shape,
                registrar.rgb_shape,
                (registrar.h_vnir, registrar.h_swir),
                interpolation=registrar.interpolation,
                vnir_wavelength_nm=1.0 + np.arange(nv),  # placeholders: VNIR maps first, then SWIR maps
                swir_wavelength_nm=1e4 + np.arange(ns),
                output_scale=getattr(registrar, "output_scale", 1.0),
            )
            self._map_registrars[key] = reg
        return reg

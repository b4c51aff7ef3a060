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

__all__ = ["INDEX_BAND_TOLERANCE_NM", "STREAM_INDICES", "TerrainMaps", "normalized_difference_nearest", "otsu_mask"]

#: an index is computed only where the cube has bands within this distance of both wavelengths [nm]
INDEX_BAND_TOLERANCE_NM = 30.0


def normalized_difference_nearest(
    cube: NDArray[np.float32], wavelength_nm: NDArray[np.float64], a_nm: float, b_nm: float
) -> NDArray[np.float32]:
    """(I_a − I_b) / (I_a + I_b) with the bands nearest to ``a_nm`` and ``b_nm`` (eqs. 15, 17).

    Parameters
    ----------
    cube : (rows, cols, bands) ndarray [reflectance]
    wavelength_nm : (bands,) ndarray [nm]
    a_nm, b_nm : float
        Wanted band centres [nm].

    Returns
    -------
    (rows, cols) ndarray of float32
        NaN where the sum is 0 or an input is NaN.
    """
    ia = int(np.argmin(np.abs(wavelength_nm - a_nm)))
    ib = int(np.argmin(np.abs(wavelength_nm - b_nm)))
    a = np.asarray(cube[..., ia], dtype=np.float32)
    b = np.asarray(cube[..., ib], dtype=np.float32)
    total = np.add(a, b)
    out = np.subtract(a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        out /= total
    np.copyto(out, np.float32(np.nan), where=total == 0)
    return out


#: terrain maps the calibrator can compute: name → (band a [nm], band b [nm], Otsu mask name or None)
STREAM_INDICES: dict[str, tuple[float, float, str | None]] = {
    "ndvi": (901.0, 661.0, "vegetation"),  # eq. 15
    "smc": (1300.0, 1119.0, None),  # eq. 17, the paper's soil-moisture index for sand
}


def otsu_mask(values: NDArray[np.float32], *, nbins: int = 256) -> NDArray[np.bool_]:
    """Binary Otsu split of the finite values: True above the threshold (vegetation for NDVI).

    :func:`hyperdrive.terrain.segmentation.otsu_split` (``skimage.filters.threshold_otsu``
    exactly, on a fast histogram).

    Parameters
    ----------
    values : (rows, cols) ndarray
    nbins : int
        Histogram bins.

    Returns
    -------
    (rows, cols) ndarray of bool
        All False when fewer than two distinct finite values exist (NaN is never True).
    """
    from hyperdrive.terrain.segmentation import otsu_split

    return otsu_split(values, nbins=nbins)[1]


def _covers(wl: NDArray[np.float64], a_nm: float, b_nm: float) -> bool:
    return bool(min(np.abs(wl - a_nm).min(), np.abs(wl - b_nm).min()) <= INDEX_BAND_TOLERANCE_NM)


class TerrainMaps:
    """Compute the streaming terrain maps on a registered cube or from native cubes.

    Parameters
    ----------
    indices : sequence of str
        Names of :data:`STREAM_INDICES`.
    """

    def __init__(self, indices: Sequence[str]) -> None:
        unknown = [i for i in indices if i not in STREAM_INDICES]
        if unknown:
            raise ConfigurationError(f"unknown terrain indices {unknown}; choose from {sorted(STREAM_INDICES)}")
        self.indices = tuple(indices)
        self._map_registrars: dict[tuple[int, int], Any] = {}

    def on_cube(self, cube: NDArray[np.float32], wl: NDArray[np.float64], *, prefix: str) -> dict[str, NDArray[Any]]:
        """Maps of one cube (rows, cols, bands) with band wavelengths ``wl`` [nm]; keys ``prefix + name``."""
        out: dict[str, NDArray[Any]] = {}
        for name in self.indices:
            a_nm, b_nm, mask_name = STREAM_INDICES[name]
            if not _covers(wl, a_nm, b_nm):
                continue
            values = normalized_difference_nearest(cube, wl, a_nm, b_nm)
            out[prefix + name] = values
            if mask_name is not None:
                out[prefix + mask_name] = otsu_mask(values)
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
            a_nm, b_nm, _ = STREAM_INDICES[name]
            cam = next((c for c in ("vnir", "swir") if _covers(wl[c], a_nm, b_nm)), None)
            if cam is not None:  # an index across both cameras needs the registered cube
                native[cam].append((name, normalized_difference_nearest(cubes[cam], wl[cam], a_nm, b_nm)))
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
            mask_name = STREAM_INDICES[name][2]
            if mask_name is not None:
                out[mask_name] = otsu_mask(out[name])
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

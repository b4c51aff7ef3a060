"""Terrain maps of the streaming calibrator: normalized differences (eqs. 14, 16) and Otsu masks.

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
    """(I_a − I_b) / (I_a + I_b) with the bands nearest to ``a_nm`` and ``b_nm`` (eqs. 14, 16).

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
    "ndvi": (901.0, 661.0, "vegetation"),  # eq. 14
    "smc": (1300.0, 1119.0, None),  # eq. 16, the paper's soil-moisture index for sand
}


def otsu_mask(values: NDArray[np.float32], *, nbins: int = 256) -> NDArray[np.bool_]:
    """Binary Otsu split of the finite values: True above the threshold (vegetation for NDVI).

    ``skimage.filters.threshold_otsu``'s histogram (``nbins`` bins over [min, max] of the finite
    values) and criterion, with a bincount over int16 bin indices; NaN pixels go to an extra bin
    instead of being gathered out first.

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
    v = np.asarray(values, dtype=np.float32)
    lo, hi = float(v.min()) if v.size else 0.0, float(v.max()) if v.size else 0.0
    finite = None
    if not (np.isfinite(lo) and np.isfinite(hi)):  # min/max propagate NaN: only then scan for it
        finite = np.isfinite(v)
        if not finite.any():
            return np.zeros(v.shape, dtype=bool)
        lo, hi = float(v[finite].min()), float(v[finite].max())
    if lo == hi:
        return np.zeros(v.shape, dtype=bool)
    width = (hi - lo) / nbins
    with np.errstate(invalid="ignore"):
        t = v - lo
        t /= width
    if nbins <= 256:
        # bin indices as uint8 and an exact integer histogram with cv2.calcHist (NaN masked out)
        import cv2

        np.minimum(t, np.float32(nbins - 1), out=t)
        with np.errstate(invalid="ignore"):
            idx8 = t.astype(np.uint8).reshape(v.shape[0], -1) if v.ndim > 1 else t.astype(np.uint8)[None, :]
        m8 = None if finite is None else finite.astype(np.uint8).reshape(idx8.shape)
        hist = cv2.calcHist([np.ascontiguousarray(idx8)], [0], m8, [nbins], [0, nbins]).ravel().astype(np.float64)
    else:
        with np.errstate(invalid="ignore"):
            idx = t.astype(np.int64)
        np.minimum(idx, nbins - 1, out=idx)
        if finite is not None:
            np.copyto(idx, nbins, where=~finite)
        hist = np.bincount(idx.ravel(), minlength=nbins + 1)[:nbins].astype(np.float64)
    centers = lo + width * (np.arange(nbins) + 0.5)
    w1 = np.cumsum(hist)
    w2 = np.cumsum(hist[::-1])[::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        m1 = np.cumsum(hist * centers) / w1
        m2 = (np.cumsum((hist * centers)[::-1]) / w2[::-1])[::-1]
    variance = w1[:-1] * w2[1:] * (m1[:-1] - m2[1:]) ** 2
    thr = centers[int(np.nanargmax(variance))]
    with np.errstate(invalid="ignore"):
        mask = np.asarray(v > thr)
    if finite is not None:
        mask &= finite  # +inf is not a value of the split
    return mask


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

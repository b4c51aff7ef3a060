"""Normalized-difference spectral indices on registered cubes (paper Section VII).

An index ``(I_a − I_b) / (I_a + I_b)`` is computed from the bands nearest the requested wavelengths;
the wavelengths actually used are reported. NaN (and inf) inputs give NaN, as does a zero
denominator. The maps are float32 and dimensionless in [−1, 1] for non-negative inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive._kernels import kernel
from hyperdrive.errors import ConfigurationError, InputError

__all__ = [
    "INDICES",
    "IndexResult",
    "SpectralIndex",
    "ndvi",
    "nearest_band",
    "normalized_difference",
    "spectral_index",
]

#: default largest allowed distance between a requested wavelength and the band used [nm]
MAX_BAND_DISTANCE_NM = 60.0


class IndexResult(NamedTuple):
    """A normalized-difference map and the band wavelengths it used.

    Attributes
    ----------
    map : (...) ndarray of float32
        Index per pixel [dimensionless]; the cube's shape without its band axis.
    used_nm_a, used_nm_b : float
        Centre wavelengths of the bands used for ``a`` and ``b`` [nm].
    """

    map: NDArray[np.float32]
    used_nm_a: float
    used_nm_b: float


@dataclass(frozen=True)
class SpectralIndex:
    """A named normalized difference ``(I_a − I_b) / (I_a + I_b)``.

    Attributes
    ----------
    name : str
        Registry key.
    band_a_nm, band_b_nm : float
        Requested wavelengths [nm].
    reference : str
        Where the index is defined.
    description : str
        What it responds to.
    """

    name: str
    band_a_nm: float
    band_b_nm: float
    reference: str
    description: str


#: indices our 669–949 nm (VNIR) and 1122–1657 nm (SWIR) bands support
INDICES: dict[str, SpectralIndex] = {
    "ndvi": SpectralIndex(
        "ndvi",
        901.0,
        661.0,
        "Rouse et al. 1974, 'Monitoring vegetation systems in the Great Plains with ERTS'; paper eq. 15 (901/661 nm)",
        "vegetation vigour: near 1 for dense healthy vegetation, < 0.5 for stressed, < 0 for water",
    ),
    "ndre": SpectralIndex(
        "ndre",
        790.0,
        720.0,
        "Barnes et al. 2000, 'Coincident detection of crop water stress, nitrogen status and canopy density' (NDRE)",
        "red-edge chlorophyll index, less saturated than NDVI on dense canopies",
    ),
    "ndwi": SpectralIndex(
        "ndwi",
        860.0,
        1240.0,
        "Gao 1996, 'NDWI—A normalized difference water index for remote sensing of vegetation liquid water'",
        "vegetation liquid water (weak 1240 nm absorption)",
    ),
    "ndii": SpectralIndex(
        "ndii",
        860.0,
        1650.0,
        "Hardisky, Klemas & Smart 1983, 'The influence of soil salinity, growth form, and leaf moisture on the "
        "spectral radiance of Spartina alterniflora canopies' (NDII, a.k.a. NDMI)",
        "canopy/soil moisture (1650 nm SWIR absorption)",
    ),
    "smc": SpectralIndex(
        "smc",
        1300.0,
        1119.0,
        "Field-calibration paper eq. 17: band pair chosen by the eq. 16 search on wet vs dry sand",
        "surface soil moisture of sand (use moisture.MoistureModel to convert to %)",
    ),
}


def _wavelengths(wavelength_nm: ArrayLike, n_bands: int) -> NDArray[np.float64]:
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size != n_bands:
        raise InputError(f"wavelength_nm must be 1-D with one entry per band ({n_bands}), got shape {wl.shape}")
    if not np.all(np.isfinite(wl)):
        raise InputError("wavelength_nm contains NaN or inf")
    return wl


def nearest_band(wavelength_nm: ArrayLike, target_nm: float, *, max_distance_nm: float | None = None) -> int:
    """Index of the band whose centre wavelength is nearest ``target_nm``.

    Parameters
    ----------
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    target_nm : float
        Requested wavelength [nm].
    max_distance_nm : float, optional
        Refuse a band further than this [nm] (default :data:`MAX_BAND_DISTANCE_NM`).

    Returns
    -------
    int
    """
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if wl.ndim != 1 or wl.size == 0:
        raise InputError("wavelength_nm must be a non-empty 1-D array [nm]")
    limit = MAX_BAND_DISTANCE_NM if max_distance_nm is None else float(max_distance_nm)
    k = int(np.argmin(np.abs(wl - float(target_nm))))
    if not abs(wl[k] - target_nm) <= limit:
        raise InputError(
            f"no band within {limit:g} nm of {target_nm:g} nm (nearest {wl[k]:.1f} nm; the cube covers "
            f"{wl.min():.0f}–{wl.max():.0f} nm); pick another wavelength or raise max_distance_nm"
        )
    return k


#: cube dtypes the fused ``normalized_difference`` kernel takes (others: the NumPy passes, same values)
_KERNEL_DTYPES = frozenset(np.dtype(t) for t in (np.float32, np.float64, np.uint16))


def normalized_difference(
    cube: ArrayLike,
    wavelength_nm: ArrayLike,
    band_a_nm: float,
    band_b_nm: float,
    *,
    max_distance_nm: float | None = None,
) -> IndexResult:
    """Normalized difference ``(I_a − I_b) / (I_a + I_b)`` of the bands nearest two wavelengths.

    Parameters
    ----------
    cube : (..., bands) array_like
        Cube (rows, cols, bands) or pixel list (n, bands); reflectance or counts.
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    band_a_nm, band_b_nm : float
        Requested wavelengths [nm].
    max_distance_nm : float, optional
        Refuse bands further than this from the request [nm] (default 60).

    Returns
    -------
    IndexResult
        ``(map, used_nm_a, used_nm_b)``; ``map`` is float32 of shape ``cube.shape[:-1]``, NaN where an
        input is NaN/inf or the denominator is 0.

    Examples
    --------
    >>> import numpy as np
    >>> res = normalized_difference(np.array([[3.0, 1.0]]), [660.0, 900.0], 900, 660)
    >>> res.map.tolist(), res.used_nm_a
    ([-0.5], 900.0)
    """
    c = np.asarray(cube)
    if c.ndim < 1 or c.dtype.kind not in "uif":
        raise InputError(f"cube must be a numeric array with bands last, got dtype {c.dtype} and shape {c.shape}")
    wl = _wavelengths(wavelength_nm, c.shape[-1])
    i = nearest_band(wl, band_a_nm, max_distance_nm=max_distance_nm)
    j = nearest_band(wl, band_b_nm, max_distance_nm=max_distance_nm)
    if i == j:
        raise InputError(
            f"{band_a_nm:g} nm and {band_b_nm:g} nm resolve to the same band ({wl[i]:.1f} nm); pick bands further apart"
        )
    fn = kernel("normalized_difference") if c.ndim == 3 and c.dtype in _KERNEL_DTYPES else None
    if fn is not None:  # one fused pass over the two band planes, the same float32 operations
        out = np.empty(c.shape[:2], dtype=np.float32)
        fn(c[..., i], c[..., j], out)
        return IndexResult(out, float(wl[i]), float(wl[j]))
    a = np.asarray(c[..., i], dtype=np.float32)
    b = np.asarray(c[..., j], dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # float32 overflow: inf → NaN below
        num = np.subtract(a, b, dtype=np.float32)
        den = np.add(a, b, dtype=np.float32)
        np.divide(num, den, out=num)
    # 0/0 is already NaN; x/0 and float32 overflow give ±inf, which become NaN too
    np.copyto(num, np.float32(np.nan), where=np.isinf(num))
    return IndexResult(num, float(wl[i]), float(wl[j]))


def spectral_index(
    name: str, cube: ArrayLike, wavelength_nm: ArrayLike, *, max_distance_nm: float | None = None
) -> IndexResult:
    """Compute a registered index (see :data:`INDICES`) by name.

    Parameters
    ----------
    name : str
        Key of :data:`INDICES` (``"ndvi"``, ``"ndre"``, ``"ndwi"``, ``"ndii"``, ``"smc"``).
    cube : (..., bands) array_like
        Cube or pixel list.
    wavelength_nm : (bands,) array_like
        Band centres [nm].
    max_distance_nm : float, optional
        See :func:`normalized_difference`.

    Returns
    -------
    IndexResult
    """
    if name not in INDICES:
        raise ConfigurationError(f"unknown index {name!r}; use one of {sorted(INDICES)}")
    idx = INDICES[name]
    return normalized_difference(cube, wavelength_nm, idx.band_a_nm, idx.band_b_nm, max_distance_nm=max_distance_nm)


def ndvi(cube: ArrayLike, wavelength_nm: ArrayLike) -> NDArray[np.float32]:
    """NDVI = (I₉₀₁ − I₆₆₁) / (I₉₀₁ + I₆₆₁) (paper eq. 15), from the nearest available bands.

    Parameters
    ----------
    cube : (..., bands) array_like
        Cube (rows, cols, bands) or pixel list; reflectance (calibrated) or counts (uncalibrated).
    wavelength_nm : (bands,) array_like
        Band centres [nm] (HYPER DRIVE: 899.4 and 669.6 nm are used).

    Returns
    -------
    ndarray of float32
        NDVI, shape ``cube.shape[:-1]`` [dimensionless]; NaN where undefined.
    """
    return spectral_index("ndvi", cube, wavelength_nm).map

"""Nearest-wavelength mapping of spectrometer pixels to camera bands (paper eqs. 6–7).

For every camera band centre Λ_I^(b) the spectrometer pixel a* = argmin_a |Λ_S^(a) − Λ_I^(b)| is
chosen, which downsamples a spectrometer reading to one value per camera band. The mapping is only
meaningful when the spectrometer range spans the camera bands, so that is checked.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import InputError

__all__ = ["nearest_indices"]


def _wavelengths(values: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"{name} must be a non-empty 1-D array of wavelengths [nm], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf; pass finite wavelengths [nm]")
    return arr


def nearest_indices(source_nm: ArrayLike, target_nm: ArrayLike) -> NDArray[np.int64]:
    """Index of the nearest source wavelength for every target wavelength (paper eqs. 6–7).

    Parameters
    ----------
    source_nm : (n_source,) array_like
        Wavelengths of the device being sampled, e.g. spectrometer pixel centres [nm].
    target_nm : (n_target,) array_like
        Wavelengths to map to, e.g. camera band centres [nm].

    Returns
    -------
    (n_target,) ndarray of int64
        ``idx[b] = argmin_a |source_nm[a] − target_nm[b]|``; on an exact tie the lower index wins.

    Raises
    ------
    InputError
        Empty, non-1-D or non-finite inputs, or a source range that does not span
        ``[min(target_nm), max(target_nm)]``.

    Examples
    --------
    >>> nearest_indices([500.0, 510.0, 520.0], [504.0, 516.0]).tolist()
    [0, 2]
    """
    src = _wavelengths(source_nm, "source_nm")
    tgt = _wavelengths(target_nm, "target_nm")
    if src.min() > tgt.min() or src.max() < tgt.max():
        raise InputError(
            f"source wavelengths [{src.min():.1f}, {src.max():.1f}] nm do not span the target range "
            f"[{tgt.min():.1f}, {tgt.max():.1f}] nm; pair the camera with a spectrometer that covers its bands"
        )
    return np.argmin(np.abs(src[None, :] - tgt[:, None]), axis=1).astype(np.int64)

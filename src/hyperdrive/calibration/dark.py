"""Per-pixel camera dark model in exposure and temperature, fitted from a campaign's dark captures.

The paper subtracts the minimum of the capped-lens frames (eqs. 6–7) and notes that the dark "is
stable once the device reaches a steady-state operating temperature" (Sec. IV-B). A sensor's dark is a
stable bias plus a dark current that grows linearly with the exposure and exponentially with
temperature, so darks taken at several exposures and temperatures fit::

    dark(t, T) = bias + current · t · 2^((T − T_ref) / doubling_c)          [counts]

per pixel (``bias`` [counts], ``current`` [counts/ms at T_ref]) with one ``doubling_c`` [°C] shared
by every pixel (a property of the detector material). For a given doubling the per-pixel fit is
linear least squares with the same 2-column design for every pixel; the doubling minimising the
total residual is found by a bounded scalar search, using only the small Gram matrix of the darks.

Fallbacks, each with its ``reason`` recorded on the model (``DarkModel.kind``):

* ``"exposure"`` — the darks cover one temperature only (span < :data:`MIN_TEMPERATURE_SPAN_C`, or
  no temperatures): ``bias + current · t`` at that temperature, no temperature term.
* ``"mean"`` — one temperature and one exposure (or too few darks): the plain mean dark, whatever
  the exposure and temperature asked for.

Examples
--------
>>> model = dark_model_from_campaign(open_campaign("campaign.zarr"))  # doctest: +SKIP
>>> dark = model.predict(1.0, 31.5)  # (rows, cols, bands) float32 [counts]  # doctest: +SKIP
>>> model.save("dark.npz"); DarkModel.load("dark.npz").kind  # doctest: +SKIP
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from hyperdrive._util import atomic_path
from hyperdrive.errors import InputError, ModelFileError
from hyperdrive.io._guard import READ_ERRORS

if TYPE_CHECKING:
    from hyperdrive.io.campaign import Campaign

__all__ = [
    "DARK_KINDS",
    "DOUBLING_RANGE_C",
    "MIN_EXPOSURE_RATIO",
    "MIN_TEMPERATURE_SPAN_C",
    "DarkModel",
    "dark_model_from_campaign",
    "fit_dark_model",
]

#: temperatures spanning less than this are "one temperature": no temperature term is fitted [°C]
MIN_TEMPERATURE_SPAN_C = 2.0
#: exposures whose longest / shortest is below this are "one exposure" [unitless]
MIN_EXPOSURE_RATIO = 1.2
#: bounds of the doubling-temperature search; InGaAs ≈ 6.4 °C, Si ≈ 8.4 °C lie well inside [°C]
DOUBLING_RANGE_C = (2.0, 30.0)
#: the model kinds, fullest first
DARK_KINDS = ("temperature", "exposure", "mean")
#: reference temperature of ``current`` (that of the measured SWIR dark frame) [°C]
REFERENCE_TEMPERATURE_C = 25.0
_FORMAT = "hyperdrive-dark-model"
_VERSION = 1
_ROW_BLOCK_ELEMENTS = 1 << 22


@dataclass(frozen=True, eq=False)
class DarkModel:
    """A per-pixel dark ``bias + current · t · 2^((T − T_ref) / doubling_c)`` (see module docstring).

    Attributes
    ----------
    bias_counts : (rows, cols, bands) float32 ndarray
        Stable offset [counts] (kind ``"mean"``: the mean dark).
    current_counts_per_ms : (rows, cols, bands) float32 ndarray
        Dark current at ``reference_temperature_c`` [counts/ms] (zero for kind ``"mean"``).
    doubling_c : float
        Temperature step that doubles the current [°C]; ``inf`` unless kind is ``"temperature"``.
    reference_temperature_c : float
        Temperature of ``current_counts_per_ms`` [°C] (kind ``"exposure"``: the darks' mean; NaN when
        the darks have no temperatures).
    kind : {"temperature", "exposure", "mean"}
    reason : str
        Why a fallback kind was taken ("" for ``"temperature"``).
    residual_rms_counts : float
        RMS of the fit residuals over every dark pixel [counts].
    n_darks : int
        Number of dark captures fitted.
    """

    bias_counts: NDArray[np.float32]
    current_counts_per_ms: NDArray[np.float32]
    doubling_c: float
    reference_temperature_c: float
    kind: str
    reason: str
    residual_rms_counts: float
    n_darks: int

    def __post_init__(self) -> None:
        b, c = np.asarray(self.bias_counts), np.asarray(self.current_counts_per_ms)
        if b.ndim != 3 or b.shape != c.shape:
            raise InputError(f"bias and current must be equal (rows, cols, bands) arrays, got {b.shape} and {c.shape}")
        if self.kind not in DARK_KINDS:
            raise InputError(f"kind must be one of {DARK_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "bias_counts", b.astype(np.float32, copy=False))
        object.__setattr__(self, "current_counts_per_ms", c.astype(np.float32, copy=False))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(rows, cols, bands) of the camera cube."""
        r, c, b = self.bias_counts.shape
        return int(r), int(c), int(b)

    def current_scale(self, integration_time_ms: float, temperature_c: float | None = None) -> float:
        """Multiplier of ``current_counts_per_ms`` at an exposure [ms] and temperature [°C] → [ms].

        Kind ``"exposure"`` and ``"mean"`` ignore the temperature; ``None`` means the reference.
        """
        t = float(integration_time_ms)
        if not (np.isfinite(t) and t > 0):
            raise InputError(f"integration_time_ms must be finite and > 0 ms, got {integration_time_ms}")
        if temperature_c is not None and not np.isfinite(float(temperature_c)):
            raise InputError(f"temperature_c must be finite [°C], got {temperature_c}")
        if self.kind != "temperature" or temperature_c is None:
            return t
        return float(t * 2.0 ** ((float(temperature_c) - self.reference_temperature_c) / self.doubling_c))

    def predict(self, integration_time_ms: float, temperature_c: float | None = None) -> NDArray[np.float32]:
        """Expected dark at an exposure [ms] and sensor temperature [°C], (rows, cols, bands) float32 [counts]."""
        k = np.float32(self.current_scale(integration_time_ms, temperature_c))
        return np.asarray(self.bias_counts + self.current_counts_per_ms * k, dtype=np.float32)

    def metadata(self) -> dict[str, Any]:
        """JSON-able scalars of the model (the arrays are ``bias_counts`` and ``current_counts_per_ms``)."""
        return {
            "doubling_c": None if not np.isfinite(self.doubling_c) else float(self.doubling_c),
            "reference_temperature_c": (
                None if not np.isfinite(self.reference_temperature_c) else float(self.reference_temperature_c)
            ),
            "kind": self.kind,
            "reason": self.reason,
            "residual_rms_counts": float(self.residual_rms_counts),
            "n_darks": int(self.n_darks),
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], bias: ArrayLike, current: ArrayLike) -> DarkModel:
        """Inverse of :meth:`metadata` with the two arrays (raises KeyError / TypeError / InputError)."""
        doubling = meta["doubling_c"]
        ref = meta["reference_temperature_c"]
        return cls(
            bias_counts=np.asarray(bias),
            current_counts_per_ms=np.asarray(current),
            doubling_c=float("inf") if doubling is None else float(doubling),
            reference_temperature_c=float("nan") if ref is None else float(ref),
            kind=str(meta["kind"]),
            reason=str(meta["reason"]),
            residual_rms_counts=float(meta["residual_rms_counts"]),
            n_darks=int(meta["n_darks"]),
        )

    def save(self, path: str | Path) -> Path:
        """Write the model as plain arrays to ``path`` (``.npz``, no pickle) atomically; returns the file."""
        target = Path(path)
        if target.suffix != ".npz":
            target = target.with_name(target.name + ".npz")
        meta = {"format": _FORMAT, "version": _VERSION, **self.metadata()}
        with atomic_path(target) as tmp, open(tmp, "wb") as fh:
            np.savez(
                fh,
                bias_counts=self.bias_counts,
                current_counts_per_ms=self.current_counts_per_ms,
                meta=np.array(json.dumps(meta)),
            )
        return target

    @classmethod
    def load(cls, path: str | Path) -> DarkModel:
        """Read a model written by :meth:`save`; :class:`ModelFileError` names the file and the problem."""
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(f"{p}: no such dark-model file; fit one with fit_dark_model(...).save(path)")
        try:
            with open(p, "rb") as fh, np.load(fh, allow_pickle=False) as data:
                missing = {"bias_counts", "current_counts_per_ms", "meta"} - set(data.files)
                if missing:
                    raise ModelFileError(f"{p}: not a hyperdrive dark model (missing entries {sorted(missing)})")
                meta = json.loads(str(data["meta"][()]))
                bias, current = data["bias_counts"], data["current_counts_per_ms"]
        except READ_ERRORS as exc:  # a damaged zip or entry (incl. unsupported zip features: NotImplementedError)
            raise ModelFileError(f"{p}: cannot read dark-model file ({exc}); it is truncated or not an .npz") from None
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise ModelFileError(f"{p}: 'meta' entry is not hyperdrive dark-model metadata")
        if meta.get("version") != _VERSION:
            raise ModelFileError(f"{p}: dark-model version {meta.get('version')!r}; this hyperdrive reads {_VERSION}")
        try:
            return cls.from_metadata(meta, bias, current)
        except (KeyError, TypeError, InputError) as exc:
            raise ModelFileError(f"{p}: inconsistent dark-model file ({exc})") from None


class _Darks:
    """Row blocks of a dark stack (n, rows, cols, bands), from memory or a campaign, as float64."""

    def __init__(self, shape: tuple[int, ...], read: Any) -> None:
        self.n, self.rows = int(shape[0]), int(shape[1])
        self.shape = tuple(int(s) for s in shape[1:])
        self._read = read
        self.step = max(1, _ROW_BLOCK_ELEMENTS // max(1, self.n * int(np.prod(shape[2:]))))

    def blocks(self) -> Any:
        for r in range(0, self.rows, self.step):
            rs = slice(r, min(r + self.step, self.rows))
            yield rs, np.asarray(self._read(rs), dtype=np.float64).reshape(self.n, -1)


def _check_conditions(n: int, integration_time_ms: ArrayLike, temperature_c: ArrayLike | None) -> tuple[Any, Any]:
    t = np.asarray(integration_time_ms, dtype=np.float64).reshape(-1)
    if t.size == 1:
        t = np.full(n, float(t[0]))
    if t.shape != (n,) or not np.all(np.isfinite(t) & (t > 0)):
        raise InputError(f"integration_time_ms must be one value > 0 ms or one per dark ({n},), got {np.shape(t)}")
    temp = None
    if temperature_c is not None:
        temp = np.asarray(temperature_c, dtype=np.float64).reshape(-1)
        if temp.shape != (n,) or not np.all(np.isfinite(temp)):
            raise InputError(f"temperature_c must be finite, one per dark ({n},) [°C], or None; got {np.shape(temp)}")
    return t, temp


def _fit(darks: _Darks, t: NDArray[np.float64], temp: NDArray[np.float64] | None, t_ref: float) -> DarkModel:
    n = darks.n
    # pass 1: Gram matrix of the darks (n × n): the residual of every candidate doubling follows from it
    gram = np.zeros((n, n))
    sq = 0.0
    for _, y in darks.blocks():
        gram += y @ y.T
        sq += float(np.sum(y * y))
    n_px = int(np.prod(darks.shape))
    span = 0.0 if temp is None else float(np.ptp(temp))
    several_t = float(t.max() / t.min()) >= MIN_EXPOSURE_RATIO
    if temp is not None and span >= MIN_TEMPERATURE_SPAN_C and n >= 3:
        kind, reason = "temperature", ""
    elif several_t and n >= 2:
        kind = "exposure"
        reason = (
            "no dark temperatures recorded"
            if temp is None
            else f"darks cover one temperature only ({span:.1f} °C span < {MIN_TEMPERATURE_SPAN_C} °C)"
        ) + ": current(T) not fitted, the current holds at every temperature"
    else:
        kind = "mean"
        what = "no temperatures" if temp is None else f"a {span:.1f} °C temperature span"
        reason = (
            f"{n} dark(s) at one exposure ({t.min():g}–{t.max():g} ms) and {what}: "
            "bias and current cannot be separated, the plain mean dark is used"
        )

    def design(doubling: float) -> NDArray[np.float64]:
        x = t if kind != "temperature" else t * 2.0 ** ((temp - t_ref) / doubling)  # type: ignore[operator]
        return np.stack([np.ones(n), x], axis=1)

    def rss(doubling: float) -> float:
        a = design(doubling)
        p = a @ np.linalg.pinv(a)  # hat matrix (n × n)
        return float(sq - np.sum(p * gram))

    if kind == "temperature":
        res = optimize.minimize_scalar(
            lambda d: rss(float(np.exp(d))),
            bounds=tuple(np.log(DOUBLING_RANGE_C)),
            method="bounded",
            options={"xatol": 1e-4},
        )
        doubling = float(np.exp(res.x))
    else:
        doubling = float("inf")
    bias = np.empty(darks.shape, dtype=np.float32)
    current = np.zeros(darks.shape, dtype=np.float32)
    if kind == "mean":
        for rs, y in darks.blocks():
            bias[rs] = y.mean(axis=0).reshape(bias[rs].shape)
        total = float(sq - np.sum(gram) / n)
    else:
        solve = np.linalg.pinv(design(doubling))  # (2, n)
        for rs, y in darks.blocks():
            coef = solve @ y
            bias[rs] = coef[0].reshape(bias[rs].shape)
            current[rs] = coef[1].reshape(current[rs].shape)
        total = rss(doubling)
    ref = t_ref if kind == "temperature" else (float(np.mean(temp)) if temp is not None else float("nan"))
    return DarkModel(
        bias_counts=bias,
        current_counts_per_ms=current,
        doubling_c=doubling,
        reference_temperature_c=ref,
        kind=kind,
        reason=reason,
        residual_rms_counts=float(np.sqrt(max(total, 0.0) / (n * n_px))),
        n_darks=n,
    )


def fit_dark_model(
    dark_counts: ArrayLike,
    integration_time_ms: ArrayLike,
    temperature_c: ArrayLike | None = None,
    *,
    reference_temperature_c: float = REFERENCE_TEMPERATURE_C,
) -> DarkModel:
    """Fit the per-pixel dark model to a stack of dark captures by least squares.

    Parameters
    ----------
    dark_counts : (n, rows, cols, bands) array_like
        Capped-lens frames [counts].
    integration_time_ms : float or (n,) array_like
        Exposure of each dark [ms].
    temperature_c : (n,) array_like or None
        Sensor temperature of each dark [°C]; None when unknown (no temperature term is fitted).
    reference_temperature_c : float
        Temperature the fitted current refers to [°C].

    Returns
    -------
    DarkModel
        Kind ``"temperature"``, or a fallback with its ``reason`` (see module docstring).

    Examples
    --------
    >>> t = np.array([1.0, 5.0, 1.0, 5.0])
    >>> temp = np.array([20.0, 20.0, 30.0, 30.0])
    >>> darks = np.broadcast_to((500 + 20 * t * 2 ** ((temp - 25) / 7))[:, None, None, None], (4, 2, 2, 1))
    >>> m = fit_dark_model(darks, t, temp)
    >>> m.kind, round(m.doubling_c, 2), round(float(m.bias_counts[0, 0, 0]), 3)
    ('temperature', 7.0, 500.0)
    """
    d = np.asarray(dark_counts)
    if d.ndim != 4 or d.shape[0] < 1:
        raise InputError(f"dark_counts must be a (n, rows, cols, bands) stack with n ≥ 1, got shape {d.shape}")
    if d.dtype.kind not in "biuf" or not np.all(np.isfinite(d)):
        raise InputError("dark_counts must hold finite real numbers [counts]")
    t, temp = _check_conditions(d.shape[0], integration_time_ms, temperature_c)
    return _fit(_Darks(d.shape, lambda rs: d[:, rs]), t, temp, float(reference_temperature_c))


def dark_model_from_campaign(
    campaign: Campaign, *, reference_temperature_c: float = REFERENCE_TEMPERATURE_C
) -> DarkModel:
    """Fit :class:`DarkModel` to a campaign's camera darks, streamed in row blocks.

    Uses ``camera_dark_integration_time_ms`` and ``camera_dark_temperature_c`` where the store has
    them (:mod:`hyperdrive.io.campaign`); an older store's darks count as taken at the campaign's
    median integration time and an unknown temperature (kind ``"mean"``, with its reason).

    Parameters
    ----------
    campaign : Campaign
    reference_temperature_c : float
        Temperature the fitted current refers to [°C].

    Returns
    -------
    DarkModel
    """
    var = campaign.dataset["camera_dark_counts"]
    shape = tuple(int(s) for s in var.shape)
    t, temp = _check_conditions(shape[0], campaign.camera_dark_integration_time_ms, campaign.camera_dark_temperature_c)
    darks = _Darks(shape, lambda rs: var.isel(row=rs).values)
    return _fit(darks, t, temp, float(reference_temperature_c))

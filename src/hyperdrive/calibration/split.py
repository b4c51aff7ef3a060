"""Train / validation / test splits of a campaign's samples (seeded).

Registry :data:`SPLITS`:

``"random"``
    80/10/10 at random (``numpy.random.default_rng(seed)`` permutation). ``n_val = n_test =
    round(0.1·n)``, but at least one each when ``n ≥ 3``; the rest is training data.
``"by-day"``
    Whole UTC days (date of ``time``) are held out, because neighbouring samples are correlated and
    a random split leaks them. With D distinct days, ``n_test_days = n_val_days = max(1, round(0.1·D))``
    and the rest train, so 3 days give train 1 / val 1 / test 1 and 10 days 8 / 1 / 1. Which days
    land where is a seeded permutation of the days. Fewer than 3 days cannot be split this way
    (:class:`~hyperdrive.errors.ConfigurationError`).
``"none"``
    No held-out data: train, val and test are all samples (evaluation is then in-sample; use it for
    the equivalence with reference fits, not for reporting accuracy).

Indices are sorted ascending within each subset so that subsets stream in store order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError

__all__ = ["SPLITS", "SUBSETS", "SplitIndices", "day_number", "leave_day_out", "sample_days", "split_samples"]

#: names of the subsets
SUBSETS = ("train", "val", "test")
_NS_PER_DAY = 86_400 * 10**9


@dataclass(frozen=True)
class SplitIndices:
    """Sample indices of each subset (sorted ascending, int64).

    Attributes
    ----------
    kind : str
        Name in :data:`SPLITS`.
    seed : int
        Seed of the permutation.
    train, val, test : (n,) ndarray of int64
        Campaign sample indices.
    """

    kind: str
    seed: int
    train: NDArray[np.int64]
    val: NDArray[np.int64]
    test: NDArray[np.int64]

    def subset(self, name: str) -> NDArray[np.int64]:
        """Indices of ``name`` in ``("train", "val", "test")``."""
        if name not in SUBSETS:
            raise InputError(f"unknown subset {name!r}; choose one of {', '.join(SUBSETS)}")
        return getattr(self, name)

    def to_dict(self) -> dict[str, object]:
        """JSON-able description (stored in model metadata so evaluation can recover the split)."""
        return {
            "kind": self.kind,
            "seed": self.seed,
            "train": self.train.tolist(),
            "val": self.val.tolist(),
            "test": self.test.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> SplitIndices:
        """Inverse of :meth:`to_dict`."""
        try:
            arrays = {k: np.asarray(d[k], dtype=np.int64).reshape(-1) for k in SUBSETS}
            return cls(str(d["kind"]), int(d["seed"]), arrays["train"], arrays["val"], arrays["test"])  # type: ignore[call-overload]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"split description is malformed ({exc}); expected kind, seed, train, val, test") from None


def _n_holdout(n: int) -> int:
    return max(1, round(0.1 * n)) if n >= 3 else 0


def _random(time_ns: NDArray[np.int64], seed: int) -> tuple[NDArray[np.int64], ...]:
    n = time_ns.size
    perm = np.random.default_rng(seed).permutation(n)
    k = _n_holdout(n)
    return perm[2 * k :], perm[:k], perm[k : 2 * k]


def _by_day(time_ns: NDArray[np.int64], seed: int) -> tuple[NDArray[np.int64], ...]:
    day = np.floor_divide(time_ns, _NS_PER_DAY)
    days = np.unique(day)
    if days.size < 3:
        raise ConfigurationError(
            f"split 'by-day' needs samples from at least 3 UTC days, the campaign has {days.size}; "
            "use --split random or record more days"
        )
    order = days[np.random.default_rng(seed).permutation(days.size)]
    k = _n_holdout(days.size)
    test_days, val_days = order[:k], order[k : 2 * k]
    test = np.flatnonzero(np.isin(day, test_days))
    val = np.flatnonzero(np.isin(day, val_days))
    train = np.flatnonzero(~np.isin(day, np.concatenate([test_days, val_days])))
    return train, val, test


def _none(time_ns: NDArray[np.int64], seed: int) -> tuple[NDArray[np.int64], ...]:
    every = np.arange(time_ns.size)
    return every, every, every


#: split name → function(time_ns, seed) → (train, val, test)
SPLITS: dict[str, Callable[[NDArray[np.int64], int], tuple[NDArray[np.int64], ...]]] = {
    "random": _random,
    "by-day": _by_day,
    "none": _none,
}


def split_samples(time_ns: ArrayLike, *, kind: str = "random", seed: int = 0) -> SplitIndices:
    """Split samples into train / val / test.

    Parameters
    ----------
    time_ns : (n_samples,) array_like of int
        Sample timestamps [ns since epoch, UTC] (only ``"by-day"`` looks at them).
    kind : str
        ``"random"`` (80/10/10), ``"by-day"`` or ``"none"`` (see module docstring).
    seed : int
        Seed; the same seed gives the same split.

    Returns
    -------
    SplitIndices

    Examples
    --------
    >>> s = split_samples(np.arange(10), kind="random", seed=0)
    >>> len(s.train), len(s.val), len(s.test)
    (8, 1, 1)
    """
    func = SPLITS.get(kind)
    if func is None:
        raise ConfigurationError(f"unknown split {kind!r}; choose one of {', '.join(SPLITS)}")
    t = np.asarray(time_ns)
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"time_ns must be a non-empty 1-D array, got shape {t.shape}")
    t = t.astype(np.int64)
    train, val, test = (np.sort(a).astype(np.int64) for a in func(t, int(seed)))
    return SplitIndices(kind, int(seed), train, val, test)


def day_number(date: Any) -> int:
    """UTC day number (days since the epoch) of a calendar date (:class:`datetime.date`)."""
    import datetime as dt

    return int(dt.datetime(date.year, date.month, date.day, tzinfo=dt.UTC).timestamp()) // 86400


def sample_days(time_ns: ArrayLike) -> NDArray[np.int64]:
    """UTC day number of every sample (days since the epoch), the unit of the by-day splits."""
    return np.floor_divide(np.asarray(time_ns, dtype=np.int64), _NS_PER_DAY)


def leave_day_out(time_ns: ArrayLike, test_day: int | Sequence[int], *, seed: int = 0) -> SplitIndices:
    """Hold out whole UTC days as the test set; validate on another whole day, train on the rest.

    Parameters
    ----------
    time_ns : (n_samples,) array_like of int
        Sample timestamps [ns since epoch, UTC].
    test_day : int or sequence of int
        UTC day number(s) to hold out (:func:`sample_days`).
    seed : int
        Picks the validation day among the others (seeded). With fewer than 3 days the validation
        set is empty (models then validate on training data, as with ``"none"``).

    Returns
    -------
    SplitIndices
        ``kind="leave-day-out"``.
    """
    day = sample_days(time_ns)
    days = np.unique(day)
    held = np.atleast_1d(np.asarray(test_day, dtype=np.int64))
    missing = [int(d) for d in held if d not in days]
    if missing:
        raise InputError(f"UTC day(s) {missing} hold no sample; choose from {days.tolist()}")
    others = days[~np.isin(days, held)]
    val_days = others[np.random.default_rng(seed).permutation(others.size)[:1]] if others.size >= 2 else others[:0]
    test = np.flatnonzero(np.isin(day, held))
    val = np.flatnonzero(np.isin(day, val_days))
    train = np.flatnonzero(~np.isin(day, np.concatenate([held, val_days])))
    return SplitIndices("leave-day-out", int(seed), train, val, test)

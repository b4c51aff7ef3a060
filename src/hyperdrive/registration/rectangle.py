"""Largest axis-aligned rectangle inside a binary mask (the common-area crop of the registration).

Two exact O(rows·cols) algorithms behind :data:`RECTANGLE_METHODS`; :func:`maximal_rectangle` dispatches.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperdrive.errors import ConfigurationError, InputError

__all__ = ["RECTANGLE_METHODS", "Box", "maximal_rectangle"]

#: ``(row0, row1, col0, col1)``, half-open [px]
Box = tuple[int, int, int, int]


def _rect_histogram_stack(mask: NDArray[np.bool_]) -> tuple[int, Box]:
    # the classic O(rows·cols) algorithm: per row, the largest rectangle under the column-height histogram
    rows, cols = mask.shape
    heights = np.zeros(cols + 1, dtype=np.int64)
    best: tuple[int, Box] = (0, (0, 0, 0, 0))
    for r in range(rows):
        heights[:cols] = np.where(mask[r], heights[:cols] + 1, 0)
        hist = heights.tolist()
        stack: list[tuple[int, int]] = []  # (start column, height), heights increasing
        for c, h in enumerate(hist):
            start = c
            while stack and stack[-1][1] >= h:
                s, sh = stack.pop()
                area = sh * (c - s)
                if area > best[0]:
                    best = (area, (r - sh + 1, r + 1, s, c))
                start = s
            stack.append((start, h))
    return best


def _rect_row_dp(mask: NDArray[np.bool_]) -> tuple[int, Box]:
    # the same O(rows·cols) bound with NumPy-vectorised rows: for each column keep the height of the
    # run of ones ending in this row and the widest [left, right) span that run admits (LeetCode 85 DP)
    rows, cols = mask.shape
    idx = np.arange(cols)
    height = np.zeros(cols, dtype=np.int64)
    left = np.zeros(cols, dtype=np.int64)
    right = np.full(cols, cols, dtype=np.int64)
    best: tuple[int, Box] = (0, (0, 0, 0, 0))
    for r in range(rows):
        row = mask[r]
        if not row.any():
            height[:] = 0
            left[:] = 0
            right[:] = cols
            continue
        height = np.where(row, height + 1, 0)
        cur_left = np.maximum.accumulate(np.where(row, 0, idx + 1))
        cur_right = np.minimum.accumulate(np.where(row, cols, idx)[::-1])[::-1]
        left = np.where(row, np.maximum(left, cur_left), 0)
        right = np.where(row, np.minimum(right, cur_right), cols)
        area = (right - left) * height
        c = int(np.argmax(area))
        if area[c] > best[0]:
            best = (int(area[c]), (r - int(height[c]) + 1, r + 1, int(left[c]), int(right[c])))
    return best


#: maximal-rectangle algorithms (both exact, O(rows·cols)); "row-dp" is vectorised and ~50× faster
RECTANGLE_METHODS: dict[str, Callable[[NDArray[np.bool_]], tuple[int, Box]]] = {
    "histogram-stack": _rect_histogram_stack,
    "row-dp": _rect_row_dp,
}


def maximal_rectangle(mask: ArrayLike, *, method: str = "row-dp") -> Box:
    """Largest axis-aligned rectangle of ``True`` pixels in a binary mask.

    Parameters
    ----------
    mask : (rows, cols) array_like of bool
        Binary mask.
    method : {"row-dp", "histogram-stack"}
        Algorithm (see :data:`RECTANGLE_METHODS`); both are exact and O(rows·cols).

    Returns
    -------
    tuple of int
        ``(row0, row1, col0, col1)``, half-open (``mask[row0:row1, col0:col1]`` is all True);
        ``(0, 0, 0, 0)`` for an all-False mask.

    Examples
    --------
    >>> import numpy as np
    >>> m = np.zeros((4, 5), bool); m[1:3, 1:5] = True
    >>> maximal_rectangle(m)
    (1, 3, 1, 5)
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputError(f"mask must be 2-D (rows, cols), got shape {m.shape}")
    if method not in RECTANGLE_METHODS:
        raise ConfigurationError(f"unknown maximal-rectangle method {method!r}; use one of {sorted(RECTANGLE_METHODS)}")
    m = m.astype(bool, copy=False)
    if not m.any():
        return (0, 0, 0, 0)
    # only the bounding box of the mask can hold the rectangle
    rr = np.flatnonzero(m.any(axis=1))
    cc = np.flatnonzero(m.any(axis=0))
    r0, c0 = int(rr[0]), int(cc[0])
    _, (a, b, c, d) = RECTANGLE_METHODS[method](m[r0 : rr[-1] + 1, c0 : cc[-1] + 1])
    return (a + r0, b + r0, c + c0, d + c0)

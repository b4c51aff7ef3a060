"""The per-frame warp engine behind :class:`~hyperdrive.registration.warp.Registrar`.

Each camera's bands are warped into the crop rectangle of the RGB frame in row tiles: for every
tile and every group of up to four bands one OpenCV call writes a small band-interleaved scratch
tile (four channels cost barely more than one: the source coordinates are computed once per
output pixel), which ``cv2.split`` then scatters into the contiguous band planes of the output.
The scratch stays in the CPU cache, so the 222 MB output of a full-size frame is written once.
Tiles are independent: with ``threads > 1`` a small pool of worker threads takes runs of
consecutive tiles in turn (OpenCV releases the GIL).

Warp methods (:data:`WARP_METHODS`):

``"float-maps"`` (default)
    ``cv2.remap`` with one precomputed interleaved float32 coordinate map (CV_32FC2) per camera,
    computed once from the homography in float64: about twice as fast as ``warpPerspective``
    (OpenCV 5), the coordinates rounded to float32 (≤ 3e-5 px at 400 px; the results differ from
    ``"perspective"`` by that sub-pixel shift times the local gradient).
``"perspective"``
    ``cv2.warpPerspective`` with the homography itself: no remap table to read per frame.
``"fixed-maps"``
    ``cv2.remap`` with ``cv2.convertMaps`` fixed-point maps (CV_16SC2 + interpolation table,
    1/32 px); kept for comparison: with OpenCV 5 it measured slower than both others.

Per frame the engine issues one OpenCV call per (tile, band group) and one ``cv2.split`` into views
of the output planes (a few microseconds of Python per call; the views are not cached, as a cache
would keep earlier output cubes alive).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from hyperdrive._kernels import kernel
from hyperdrive._pool import ChunkPool
from hyperdrive.errors import ConfigurationError

__all__ = ["DEFAULT_TILE_ROWS", "WARP_METHODS", "CameraWarp", "TileEngine"]

#: warp method names (see the module docstring); the first is the default
WARP_METHODS = ("float-maps", "perspective", "fixed-maps")
#: output rows per tile: a 4-channel float32 scratch tile of a 1666-px-wide crop is ~0.4 MB (L2-sized)
DEFAULT_TILE_ROWS = 16
#: runs of consecutive tiles handed to each worker thread per frame
_CHUNKS_PER_THREAD = 4


def _groups(n_bands: int) -> list[tuple[int, int, int]]:
    """``(start, stop, channels)`` band groups; OpenCV's fast paths take 1, 3 or 4 channels, so 2 → 3."""
    out = []
    for s in range(0, n_bands, 4):
        e = min(s + 4, n_bands)
        out.append((s, e, 3 if e - s == 2 else e - s))
    return out


@lru_cache(maxsize=16)
def _split_tables(n_bands: int, n_pixels: int) -> tuple[NDArray[np.int64], ...]:
    """Slot tables of the ``split_bands`` kernel: source band, output offset and stride per slot."""
    band, off, step = [], [], []
    base = 0
    for s, e, ch in _groups(n_bands):
        for c, b in enumerate(list(range(s, e)) + [e - 1] * (ch - (e - s))):
            band.append(b)
            off.append(base + c)
            step.append(ch)
        base += ch * n_pixels
    return tuple(np.asarray(x, dtype=np.int64) for x in (band, off, step))


def _group_parts(cube: NDArray[Any]) -> list[NDArray[Any]]:
    """Each band group of :func:`_groups` as a contiguous (rows, cols, ch) array (a 2-band group padded by a repeat).

    One pass of the ``split_bands`` kernel for a C-contiguous float32 cube; otherwise one NumPy
    copy per group. Either way a copy: the same values.
    """
    rows, cols, nb = cube.shape
    groups = _groups(nb)
    fn = kernel("split_bands") if cube.dtype == np.float32 and cube.flags.c_contiguous and cube.size else None
    if fn is None:
        idx = [list(range(s, e)) + [e - 1] * (ch - (e - s)) for s, e, ch in groups]
        return [
            np.ascontiguousarray(cube[..., i] if ch != e - s else cube[..., s:e])
            for (s, e, ch), i in zip(groups, idx, strict=True)
        ]
    npix = rows * cols
    flat = np.empty(npix * sum(ch for _, _, ch in groups), dtype=np.float32)
    fn(cube.reshape(-1), nb, *_split_tables(nb, npix), flat)
    parts, base = [], 0
    for _, _, ch in groups:
        parts.append(flat[base : base + ch * npix].reshape(rows, cols, ch))
        base += ch * npix
    return parts


class CameraWarp:
    """One camera's mapping into the crop: homography or remap tables, per-tile.

    Parameters
    ----------
    h_crop : (3, 3) ndarray
        Cube pixels → crop pixels, (x, y) = (col, row).
    out_shape : tuple of int
        ``(rows, cols)`` of the crop [px].
    flag : int
        OpenCV interpolation flag.
    method : str
        One of :data:`WARP_METHODS`.
    """

    def __init__(self, h_crop: NDArray[np.float64], out_shape: tuple[int, int], flag: int, method: str) -> None:
        if method not in WARP_METHODS:
            raise ConfigurationError(f"unknown warp method {method!r}; use one of {list(WARP_METHODS)}")
        self.h = h_crop
        self.rows, self.cols = out_shape
        self.flag = flag
        self.method = method
        self._maps: tuple[Any, Any] | None = None
        self._tile_maps: dict[int, tuple[Any, Any]] = {}
        if method != "perspective":
            inv = np.linalg.inv(h_crop)
            x = np.arange(self.cols, dtype=np.float64)
            y = np.arange(self.rows, dtype=np.float64)[:, None]
            den = inv[2, 0] * x + inv[2, 1] * y + inv[2, 2]
            mx = ((inv[0, 0] * x + inv[0, 1] * y + inv[0, 2]) / den).astype(np.float32)
            my = ((inv[1, 0] * x + inv[1, 1] * y + inv[1, 2]) / den).astype(np.float32)
            if method == "fixed-maps" and flag != cv2.INTER_NEAREST:
                self._maps = cv2.convertMaps(mx, my, cv2.CV_16SC2)
            else:
                self._maps = (np.dstack([mx, my]), None)  # one CV_32FC2 map: a single read stream

    def tile(self, src: NDArray[np.float32], r: int, h: int, dst: NDArray[np.float32]) -> None:
        """Warp ``src`` into output rows ``r … r+h`` (``dst``: (h, cols[, channels]), contiguous)."""
        if self._maps is None:
            m = self.h.copy()
            m[1] -= r * m[2]  # T(0, −r) · H: the tile's first row becomes row 0
            cv2.warpPerspective(
                src, m, (self.cols, h), dst=dst, flags=self.flag, borderMode=cv2.BORDER_REPLICATE
            )  # replicate: the crop lies inside the valid area; only sub-pixel rounding can touch the border
        else:
            maps = self._tile_maps.get(r)
            if maps is None:  # the map rows of a tile, cut once (a benign race: both threads cut the same views)
                m1, m2 = self._maps
                maps = self._tile_maps[r] = (m1[r : r + h], None if m2 is None else m2[r : r + h])
            cv2.remap(src, maps[0], maps[1], self.flag, dst=dst, borderMode=cv2.BORDER_REPLICATE)


class TileEngine:
    """Warp several cameras' cubes into band planes (or a band-interleaved cube) tile by tile.

    Parameters
    ----------
    cameras : sequence of CameraWarp
    dest : sequence of (n_bands,) int arrays
        Output band index of each camera band (bands sorted by wavelength).
    out_shape : tuple of int
        ``(rows, cols, bands)`` of the output.
    tile_rows : int
        Output rows per tile.
    threads : int
        Worker threads over tiles (1: run in the calling thread).
    """

    def __init__(
        self,
        cameras: Sequence[CameraWarp],
        dest: Sequence[NDArray[np.intp]],
        out_shape: tuple[int, int, int],
        *,
        tile_rows: int = DEFAULT_TILE_ROWS,
        threads: int = 1,
    ) -> None:
        self.cameras = list(cameras)
        self.dest = [np.asarray(d, dtype=np.intp) for d in dest]
        self._dest_lists = [[int(k) for k in d] for d in self.dest]  # Python ints index views fastest
        self.rows, self.cols, self.bands = out_shape
        self.tile_rows = max(1, int(tile_rows))
        self.threads = max(1, int(threads))
        self._starts = list(range(0, self.rows, self.tile_rows))
        # the pool takes runs of consecutive tiles (_CHUNKS_PER_THREAD per thread): a few hand-offs
        # per frame instead of one per tile, still enough pieces to even out a busy core
        n = max(1, min(len(self._starts), self.threads * _CHUNKS_PER_THREAD))
        step = -(-len(self._starts) // n)
        self._chunks = [self._starts[i : i + step] for i in range(0, len(self._starts), step)]
        self._local = threading.local()
        self._pool = ChunkPool(self.threads)

    def _scratch(self, key: str, shape: tuple[int, ...]) -> NDArray[np.float32]:
        buf: dict[tuple[str, tuple[int, ...]], NDArray[np.float32]] | None = getattr(self._local, "buf", None)
        if buf is None:
            buf = self._local.buf = {}
        arr = buf.get((key, shape))
        if arr is None:
            arr = buf[(key, shape)] = np.empty(shape, dtype=np.float32)
        return arr

    @staticmethod
    def _sources(cube: NDArray[np.float32], flag: int) -> list[tuple[int, int, Any, Any]]:
        """Per band group: (start, stop, value source, weight source or None) as contiguous small arrays."""
        check = flag != cv2.INTER_NEAREST  # nearest-neighbour carries NaN as it is
        out = []
        for (s, e, ch), part in zip(_groups(cube.shape[2]), _group_parts(cube), strict=True):
            weight = None
            if check and part.dtype.kind == "f" and not np.isfinite(part).all():
                # only groups holding NaN take the weighted path (two warps and a division)
                fw = np.isfinite(part)
                weight = fw.astype(np.float32)
                part = np.where(fw, part, np.float32(0))
            if ch == 1:
                part = part[..., 0]
                weight = None if weight is None else weight[..., 0]
            out.append((s, e, part, weight))
        return out

    def run(self, cubes: Sequence[NDArray[np.float32]], out: NDArray[np.float32], *, planes: bool) -> None:
        """Warp ``cubes`` (one per camera) into ``out``: (bands, rows, cols) planes or (rows, cols, bands)."""
        sources = [self._sources(c, cam.flag) for c, cam in zip(cubes, self.cameras, strict=True)]

        def job(starts: Sequence[int]) -> None:
            for r in starts:
                self._tile(sources, out, r, planes)

        self._pool.run(job, self._chunks, whole=self._starts)

    def _tile(
        self, sources: list[list[tuple[int, int, Any, Any]]], out: NDArray[np.float32], r: int, planes: bool
    ) -> None:
        h = min(self.tile_rows, self.rows - r)
        # band planes are written in place; a band-interleaved output gets tile-local planes first,
        # interleaved at the end of the tile by one transposing copy (cache-resident)
        block = out[:, r : r + h] if planes else self._scratch("tile", (self.bands, h, self.cols))
        for cam, dest, groups in zip(self.cameras, self._dest_lists, sources, strict=True):
            for s, e, part, weight in groups:
                ch = 1 if part.ndim == 2 else part.shape[2]
                if ch == 1 and weight is None:  # one band: straight into its plane
                    cam.tile(part, r, h, block[dest[s]])
                    continue
                shape = (h, self.cols) if ch == 1 else (h, self.cols, ch)
                scr = self._scratch("v", shape)
                cam.tile(part, r, h, scr)
                if weight is not None:
                    w = self._scratch("w", shape)
                    cam.tile(weight, r, h, w)
                    with np.errstate(divide="ignore", invalid="ignore"):
                        np.divide(scr, w, out=scr)
                    # NaN when less than half of the interpolation weight came from finite pixels
                    np.copyto(scr, np.float32(np.nan), where=w < 0.5)
                if ch == 1:
                    block[dest[s]] = scr
                    continue
                targets = [block[d] for d in dest[s:e]]
                if ch > e - s:
                    targets.append(self._scratch("pad", (h, self.cols)))
                cv2.split(scr, targets)
        if not planes:
            np.copyto(out[r : r + h], block.transpose(1, 2, 0))

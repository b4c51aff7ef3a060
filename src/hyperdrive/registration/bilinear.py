"""The fused bilinear warp behind :class:`~hyperdrive.registration.warp.Registrar` (numba).

The homographies are fixed per camera, so the source pixel and the two bilinear weights of every
output pixel are computed once (:func:`bilinear_table`, cached on the homography and the shapes):
the same float32 coordinates as the ``"float-maps"`` remap tables, computed in float64 and
rounded. Each frame is then one pass of the ``warp_bilinear_rows`` kernel
(:mod:`hyperdrive.registration._simd`) per camera and run of output rows: it reads the
band-interleaved source (the bands of one source pixel are contiguous, so the interpolation is
one 8- or 4-lane vector operation per eight or four bands), writes one output row into a
cache-resident scratch in groups of eight bands and transposes it into the output band planes
(8×8 register transposes: eight columns of eight bands per step), so each output value is written
once and no temporary cube is made. While a row computes, its output cache lines are fetched for
writing, so the stores that follow find them in the cache instead of waiting on memory. Band
counts that are not a multiple of four are padded with zero bands in a per-thread copy of the
source.

NaN sources keep the semantics of the OpenCV path (:mod:`hyperdrive.registration.tiles`): an
output value with a NaN in its 2×2 support is the interpolated finite values over the interpolated
finite weight, and NaN where that weight is below 0.5.

The engine is used for bilinear interpolation into band planes when numba is available; otherwise
:class:`~hyperdrive.registration.tiles.TileEngine` runs ``cv2.remap`` on the same float32
coordinates (the results agree to float32 rounding: OpenCV orders the interpolation arithmetic
differently). :func:`warp_reference` is the NumPy twin of the kernel (same bits; for the tests).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hyperdrive._kernels import kernel
from hyperdrive._pool import ChunkPool

__all__ = ["FUSED_MIN_BANDS", "BilinearTable", "FusedEngine", "bilinear_table", "uses_fused", "warp_reference"]

#: runs of consecutive output rows handed to each worker thread per frame
_CHUNKS_PER_THREAD = 4
#: output columns per block of the kernel's scratch: a whole row of the paper's crop (1666 columns,
#: 160 KiB for 24 bands, in the L2 cache); shorter runs per band plane made the stores slower
_BLOCK_COLS = 2048
#: output rows per tile of a band-interleaved output (a 33-band tile of a 1666-px crop is ~1.7 MB)
_BIP_TILE_ROWS = 8
_TABLES: OrderedDict[tuple[bytes, tuple[int, ...]], BilinearTable] = OrderedDict()
_TABLES_LOCK = threading.Lock()
#: tables kept: two cameras × a few registrars (≈ 20 MB per camera at 1012×1666)
_TABLES_MAX = 4


@dataclass(frozen=True)
class BilinearTable:
    """Per output pixel of a ``(rows, cols)`` crop: flat source pixel of the 2×2 support and weights.

    Attributes
    ----------
    idx : (rows·cols,) ndarray of int32
        ``iy·src_cols + ix`` of the top-left support pixel (clamped so the 2×2 support lies inside).
    ax, ay : (rows·cols,) ndarray of float32
        Weights of the right column and of the lower row, in [0, 1] [unitless].
    src_shape, out_shape : tuple of int
        ``(rows, cols)`` of the source and of the output [px].
    """

    idx: NDArray[np.int32]
    ax: NDArray[np.float32]
    ay: NDArray[np.float32]
    src_shape: tuple[int, int]
    out_shape: tuple[int, int]


def _build(h_crop: NDArray[np.float64], src_shape: tuple[int, int], out_shape: tuple[int, int]) -> BilinearTable:
    rows, cols = out_shape
    sh, sw = src_shape
    inv = np.linalg.inv(h_crop)
    x = np.arange(cols, dtype=np.float64)
    y = np.arange(rows, dtype=np.float64)[:, None]
    den = inv[2, 0] * x + inv[2, 1] * y + inv[2, 2]
    # the coordinates of CameraWarp's "float-maps" tables: float64, rounded to float32
    mx = ((inv[0, 0] * x + inv[0, 1] * y + inv[0, 2]) / den).astype(np.float32).reshape(-1)
    my = ((inv[1, 0] * x + inv[1, 1] * y + inv[1, 2]) / den).astype(np.float32).reshape(-1)
    # clamping the support and the weight reproduces BORDER_REPLICATE within one pixel of the edge
    ix = np.clip(np.floor(mx), 0, sw - 2).astype(np.int64)
    iy = np.clip(np.floor(my), 0, sh - 2).astype(np.int64)
    ax = np.clip(mx - ix.astype(np.float32), np.float32(0), np.float32(1)).astype(np.float32)
    ay = np.clip(my - iy.astype(np.float32), np.float32(0), np.float32(1)).astype(np.float32)
    idx = (iy * sw + ix).astype(np.int32)
    for a in (idx, ax, ay):
        a.setflags(write=False)
    return BilinearTable(idx, ax, ay, (sh, sw), (rows, cols))


def bilinear_table(
    h_crop: NDArray[np.float64], src_shape: tuple[int, int], out_shape: tuple[int, int]
) -> BilinearTable:
    """The (cached) :class:`BilinearTable` of a cube → crop homography ``h_crop`` on (x, y) = (col, row).

    ``src_shape`` must be at least 2×2 [px].
    """
    h = np.ascontiguousarray(h_crop, dtype=np.float64)
    key = (h.tobytes(), (*src_shape, *out_shape))
    with _TABLES_LOCK:
        table = _TABLES.get(key)
        if table is not None:
            _TABLES.move_to_end(key)
            return table
    table = _build(h, (int(src_shape[0]), int(src_shape[1])), (int(out_shape[0]), int(out_shape[1])))
    with _TABLES_LOCK:
        _TABLES[key] = table
        while len(_TABLES) > _TABLES_MAX:
            _TABLES.popitem(last=False)
    return table


def _padded_bands(n: int) -> int:
    return -(-n // 4) * 4


def warp_reference(
    src: NDArray[np.float32], table: BilinearTable, dest: Sequence[int], out: NDArray[np.float32], *, check_nan: bool
) -> None:
    """NumPy twin of the ``warp_bilinear_rows`` kernel: the same float32 operations, the same bits.

    ``src`` is the (rows, cols, bands) float32 source, ``out`` the (planes, rows, cols) output;
    band ``b`` is written to plane ``dest[b]``.
    """
    nb = src.shape[2]
    s = src.reshape(-1, nb)
    i = table.idx.astype(np.int64)
    sw = table.src_shape[1]
    wx, wy = table.ax[:, None], table.ay[:, None]
    a00, a01, a10, a11 = s[i], s[i + 1], s[i + sw], s[i + sw + 1]
    v0 = a00 + wx * (a01 - a00)
    v1 = a10 + wx * (a11 - a10)
    v = v0 + wy * (v1 - v0)
    if check_nan:
        bad = np.isnan(v)
        if bad.any():
            z = np.float32(0)
            q = [np.where(np.isnan(a), z, a) for a in (a00, a01, a10, a11)]
            f = [(~np.isnan(a)).astype(np.float32) for a in (a00, a01, a10, a11)]
            n0 = q[0] + wx * (q[1] - q[0])
            n1 = q[2] + wx * (q[3] - q[2])
            num = n0 + wy * (n1 - n0)
            w0 = f[0] + wx * (f[1] - f[0])
            w1 = f[2] + wx * (f[3] - f[2])
            w = w0 + wy * (w1 - w0)
            with np.errstate(divide="ignore", invalid="ignore"):
                fixed = np.where(w >= np.float32(0.5), num / w, np.float32(np.nan))
            v = np.where(bad, fixed, v)
    rows, cols = table.out_shape
    for b in range(nb):
        out[dest[b]] = v[:, b].reshape(rows, cols)


class FusedEngine:
    """Warp several cameras' band-interleaved cubes into band planes with the fused bilinear kernel.

    Parameters
    ----------
    tables : sequence of BilinearTable
        One per camera (:func:`bilinear_table`).
    dest : sequence of (n_bands,) int arrays
        Output plane of each camera band (bands sorted by wavelength).
    out_shape : tuple of int
        ``(rows, cols, bands)`` of the output.
    threads : int
        Worker threads over runs of output rows (1: run in the calling thread).
    """

    def __init__(
        self,
        tables: Sequence[BilinearTable],
        dest: Sequence[NDArray[np.intp]],
        out_shape: tuple[int, int, int],
        *,
        threads: int = 1,
    ) -> None:
        fn = kernel("warp_bilinear_rows")
        if fn is None:
            raise RuntimeError("FusedEngine needs numba (hyperdrive._kernels.kernel('warp_bilinear_rows'))")
        self._fn = fn
        self.tables = list(tables)
        self.dest = [np.ascontiguousarray(d, dtype=np.int64) for d in dest]
        self.rows, self.cols, self.bands = out_shape
        self.threads = max(1, int(threads))
        n = max(1, min(self.rows, self.threads * _CHUNKS_PER_THREAD))
        step = -(-self.rows // n)
        self._chunks = [(r, min(r + step, self.rows)) for r in range(0, self.rows, step)]
        self._local = threading.local()
        self._pool = ChunkPool(self.threads)

    def _buffer(self, key: str, size: int) -> NDArray[np.float32]:
        bufs: dict[tuple[str, int], NDArray[np.float32]] | None = getattr(self._local, "buf", None)
        if bufs is None:
            bufs = self._local.buf = {}
        arr = bufs.get((key, size))
        if arr is None:
            arr = bufs[(key, size)] = np.zeros(size, dtype=np.float32)  # zeros: padding bands stay finite
        return arr

    def _source(self, cube: NDArray[np.float32], k: int) -> tuple[NDArray[np.float32], int]:
        """The flat band-interleaved source with the band count padded to a multiple of 4."""
        rows, cols, nb = cube.shape
        nbp = _padded_bands(nb)
        if nbp == nb and cube.flags.c_contiguous:
            return cube.reshape(-1), nb
        buf = self._buffer(f"src{k}", rows * cols * nbp)
        buf.reshape(rows, cols, nbp)[..., :nb] = cube
        return buf, nbp

    def run(
        self, cubes: Sequence[NDArray[np.float32]], out: NDArray[np.float32], nan: Sequence[bool], *, planes: bool
    ) -> None:
        """Warp ``cubes`` (float32 (rows, cols, bands), one per camera) into ``out``.

        ``out`` is (bands, rows, cols) planes, or with ``planes=False`` a (rows, cols, bands)
        cube, filled through cache-sized tiles of planes and one transposing copy per tile.
        ``nan[k]``: whether cube *k* may hold NaN (False skips the NaN check of the results).
        """
        srcs = [self._source(c, k) for k, c in enumerate(cubes)]
        npix = self.rows * self.cols

        def warp(r0: int, r1: int, dst: NDArray[np.float32], row0: int, n: int) -> None:
            for (src, nbp), table, dest, check in zip(srcs, self.tables, self.dest, nan, strict=True):
                scr = self._buffer("row", min(self.cols, _BLOCK_COLS) * nbp)
                self._fn(src, nbp, table.src_shape[1], table.idx, table.ax, table.ay, r0, r1, self.cols, dest, dst,
                         n, row0, scr, bool(check))  # fmt: skip

        def job(span: tuple[int, int]) -> None:
            if planes:
                warp(span[0], span[1], out.reshape(-1), 0, npix)
                return
            for r in range(span[0], span[1], _BIP_TILE_ROWS):
                h = min(_BIP_TILE_ROWS, span[1] - r)
                tile = self._buffer("tile", self.bands * _BIP_TILE_ROWS * self.cols)[: self.bands * h * self.cols]
                warp(r, r + h, tile, r, h * self.cols)
                np.copyto(out[r : r + h], tile.reshape(self.bands, h, self.cols).transpose(1, 2, 0))

        self._pool.run(job, self._chunks, whole=(0, self.rows))


#: fewest bands per camera for the fused kernel: it pays a fixed cost per output pixel and camera,
#: which OpenCV's one-channel remap undercuts for one or two bands (e.g. index maps)
FUSED_MIN_BANDS = 4


def uses_fused(interpolation_flag: int, method: str, n_bands: Sequence[int] = (FUSED_MIN_BANDS,)) -> bool:
    """Whether :class:`FusedEngine` runs this configuration (bilinear float maps, numba available,
    at least :data:`FUSED_MIN_BANDS` bands in every camera)."""
    import cv2

    return (
        interpolation_flag == cv2.INTER_LINEAR
        and method == "float-maps"
        and min(n_bands) >= FUSED_MIN_BANDS
        and kernel("warp_bilinear_rows") is not None
    )

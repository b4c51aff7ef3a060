"""numba kernel for small mosaic cells (:func:`hyperdrive.sensors.mosaic.demosaic`), with explicit SIMD.

Imported only when numba is enabled (``hyperdrive._kernels.kernel("gather_runs")``).

When the output bands of each mosaic row are consecutive mosaic columns (the SWIR camera's 3×3
cell: bands 0–2 are mosaic row 1, 3–5 row 2, 6–8 row 0), a cube pixel is a few *runs* of at most
four contiguous sensor pixels, each copied to contiguous output slots. One 4-lane load, conversion
to float32 and store per run replaces a scalar load, convert and store per value. Runs are
stored in slot order; a run shorter than four writes its spare lanes into the next slots, which
the next run (or the next pixel) overwrites, so the last pixel of the cube is copied value by
value. The values are the same float32 conversions as the scalar gather (same bits).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["gather_runs"]


@intrinsic
def _run4(typingctx: Any, frame: Any, src: Any, out: Any, dst: Any, n_valid: Any, exponent: Any) -> Any:
    """``out[dst : dst+4] = float32(frame[src : src+4])``; True when one of the first ``n_valid``
    values has all ``exponent`` bits set (a float frame's inf or NaN; always False for integers)."""
    is_float = isinstance(frame.dtype, types.Float)
    sig = types.boolean(frame, src, out, dst, n_valid, exponent)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        frame_v, src_v, out_v, dst_v, nv_v, exp_v = args
        fa = context.make_array(signature.args[0])(context, builder, frame_v)
        oa = context.make_array(signature.args[2])(context, builder, out_v)
        f4 = ir.VectorType(ir.FloatType(), 4)
        i32x4 = ir.VectorType(ir.IntType(32), 4)
        elem = context.get_data_type(signature.args[0].dtype)
        ptr = builder.bitcast(builder.gep(fa.data, [src_v], inbounds=True), ir.VectorType(elem, 4).as_pointer())
        raw = builder.load(ptr, align=1)
        if is_float:
            vals = raw
        else:
            wide = builder.zext(raw, i32x4) if elem.width < 32 else raw
            vals = builder.sitofp(wide, f4)  # zero-extended to 32 bits: non-negative, so exact
        optr = builder.bitcast(builder.gep(oa.data, [dst_v], inbounds=True), f4.as_pointer())
        builder.store(vals, optr, align=4)
        if not is_float:
            return ir.Constant(ir.IntType(1), 0)
        undef = ir.Constant(i32x4, ir.Undefined)
        zero4 = ir.Constant(i32x4, [0, 0, 0, 0])

        def splat(x: Any) -> Any:
            return builder.shuffle_vector(
                builder.insert_element(undef, x, ir.Constant(ir.IntType(32), 0)), undef, zero4
            )

        e = splat(builder.trunc(exp_v, ir.IntType(32)))
        bits = builder.and_(builder.bitcast(vals, i32x4), e)
        bad = builder.icmp_unsigned("==", bits, e)
        lane = ir.Constant(i32x4, [0, 1, 2, 3])
        bad = builder.and_(bad, builder.icmp_unsigned("<", lane, splat(builder.trunc(nv_v, ir.IntType(32)))))
        return builder.icmp_unsigned("!=", builder.bitcast(bad, ir.IntType(4)), ir.Constant(ir.IntType(4), 0))

    return sig, codegen


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def gather_runs(
    frame: Any,
    first: int,
    row_step: int,
    col_step: int,
    run_src: Any,
    run_dst: Any,
    run_len: Any,
    rows: int,
    cols: int,
    nb: int,
    out: Any,
    exponent: int,
    unread: Any,
) -> int:  # pragma: no cover - compiled
    """Cube pixel ``(i, j)`` copies run ``q``: ``run_len[q]`` (≤ 4) sensor pixels from
    ``first + i·row_step + j·col_step + run_src[q]`` to slots ``run_dst[q] …`` of ``out[(i·cols + j)·nb :]``.

    ``frame`` and ``out`` are flat; the runs tile the ``nb`` slots in increasing order and the
    frame holds three readable values past every run. With ``exponent`` (float frames) returns the
    number of runs holding a non-finite value plus the number of non-finite frame values at the
    indices ``unread`` (the pixels no run reads); 0 for integer frames.
    """
    n_runs = run_src.size
    bad = 0
    n_cells = rows * cols
    for i in range(rows):
        row = first + i * row_step
        o_row = i * cols * nb
        last = cols - 1 if i == rows - 1 else cols  # the last pixel has no slots after it to spill into
        for j in range(last):
            base = row + j * col_step
            o = o_row + j * nb
            for q in range(np.uint64(n_runs)):
                bad += _run4(frame, base + run_src[q], out, o + run_dst[q], run_len[q], exponent)  # type: ignore[call-arg]
    if n_cells:
        base = first + (rows - 1) * row_step + (cols - 1) * col_step
        o = (n_cells - 1) * nb
        for q in range(n_runs):
            for k in range(run_len[q]):
                v = frame[base + run_src[q] + k]
                out[o + run_dst[q] + k] = np.float32(v)
                if exponent and not np.isfinite(v):
                    bad += 1
    if exponent:
        for k in range(unread.size):
            bad += not np.isfinite(frame[np.uint64(unread[k])])
    return bad

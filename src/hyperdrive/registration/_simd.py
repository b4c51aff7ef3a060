"""numba kernel of the fused bilinear warp (:mod:`hyperdrive.registration.bilinear`), with explicit SIMD.

Imported only when numba is enabled (``hyperdrive._kernels.kernel("warp_bilinear_rows")``).

numba leaves LLVM's straight-line (SLP) vectoriser off, and its loop vectoriser handles the short
per-pixel band loops (9 or 24 bands) poorly: it interleaves four 8-lane vectors, so a 24-band loop
runs its scalar remainder only, and every pixel pays for the loop's runtime alias checks. The two
intrinsics here emit the vector instructions directly: one 8- or 4-lane bilinear interpolation of
contiguous bands from the four support pixels. Each lane computes exactly the scalar float32
expression ``v0 = a00 + ax·(a01 − a00)``, ``v1 = a10 + ax·(a11 − a10)``, ``v = v0 + ay·(v1 − v0)``
(IEEE operations one by one, no fused multiply-add), so the results are the bits of
:func:`~hyperdrive.registration.bilinear.warp_reference`.

A third intrinsic transposes eight columns of eight bands in registers (the usual three shuffle
stages), so a row reaches the band planes in vector stores, and a fourth issues ``prefetchw`` for
the row's output cache lines while the row computes: a 220 MB cube does not stay in the cache, and
without it every store of the transposition waited on a read for ownership. The per-pixel loop is
compiled once per common band count with its group loop unrolled (about a third faster than a loop
over a runtime group count, which kept its state on the stack).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["warp_bilinear_rows"]


def _lerp_codegen(lanes: int, nan_flag: bool) -> Any:
    def typer(typingctx: Any, src: Any, i00: Any, step_x: Any, step_y: Any, wx: Any, wy: Any, dst: Any, o: Any) -> Any:
        sig = types.boolean(src, i00, step_x, step_y, wx, wy, dst, o)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            src_v, i00_v, sx_v, sy_v, wx_v, wy_v, dst_v, o_v = args
            src_a = context.make_array(signature.args[0])(context, builder, src_v)
            dst_a = context.make_array(signature.args[6])(context, builder, dst_v)
            vec = ir.VectorType(ir.FloatType(), lanes)
            zero = ir.Constant(ir.VectorType(ir.IntType(32), lanes), [0] * lanes)
            undef = ir.Constant(vec, ir.Undefined)

            def load(off: Any) -> Any:
                ptr = builder.gep(src_a.data, [off], inbounds=True)
                return builder.load(builder.bitcast(ptr, vec.as_pointer()), align=4)

            def splat(x: Any) -> Any:
                return builder.shuffle_vector(
                    builder.insert_element(undef, x, ir.Constant(ir.IntType(32), 0)), undef, zero
                )

            a00 = load(i00_v)
            a01 = load(builder.add(i00_v, sx_v))
            a10 = load(builder.add(i00_v, sy_v))
            a11 = load(builder.add(builder.add(i00_v, sy_v), sx_v))
            ax, ay = splat(wx_v), splat(wy_v)
            v0 = builder.fadd(a00, builder.fmul(ax, builder.fsub(a01, a00)))
            v1 = builder.fadd(a10, builder.fmul(ax, builder.fsub(a11, a10)))
            v = builder.fadd(v0, builder.fmul(ay, builder.fsub(v1, v0)))
            out = builder.gep(dst_a.data, [o_v], inbounds=True)
            builder.store(v, builder.bitcast(out, vec.as_pointer()), align=4)
            if not nan_flag:
                return ir.Constant(ir.IntType(1), 0)
            bad = builder.bitcast(builder.fcmp_unordered("uno", v, v), ir.IntType(lanes))
            return builder.icmp_unsigned("!=", bad, ir.Constant(ir.IntType(lanes), 0))

        return sig, codegen

    return typer


def _transpose_codegen(typingctx: Any, scr: Any, so: Any, out: Any, offs: Any) -> Any:
    sig = types.void(scr, so, out, offs)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        scr_v, so_v, out_v, offs_v = args
        scr_a = context.make_array(signature.args[0])(context, builder, scr_v)
        out_a = context.make_array(signature.args[2])(context, builder, out_v)
        vec = ir.VectorType(ir.FloatType(), 8)
        i64 = ir.IntType(64)

        def shuffle(a: Any, b: Any, mask: list[int]) -> Any:
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(ir.IntType(32), 8), mask))

        rows = []  # rows[j]: the eight bands of column j
        for j in range(8):
            ptr = builder.gep(scr_a.data, [builder.add(so_v, ir.Constant(i64, 8 * j))], inbounds=True)
            rows.append(builder.load(builder.bitcast(ptr, vec.as_pointer()), align=4))
        # the usual three stages: pairs of columns interleaved, then pairs of pairs, then the 128-bit halves
        lo, hi = [0, 8, 1, 9, 4, 12, 5, 13], [2, 10, 3, 11, 6, 14, 7, 15]
        t = [shuffle(rows[j], rows[j + 1], m) for j in range(0, 8, 2) for m in (lo, hi)]
        lo2, hi2 = [0, 1, 8, 9, 4, 5, 12, 13], [2, 3, 10, 11, 6, 7, 14, 15]
        q = [shuffle(t[a], t[a + 2], m) for a in (0, 1, 4, 5) for m in (lo2, hi2)]  # bands k and k+4
        low, high = [0, 1, 2, 3, 8, 9, 10, 11], [4, 5, 6, 7, 12, 13, 14, 15]
        for k in range(4):
            for band, mask in ((k, low), (k + 4, high)):
                ptr = builder.gep(out_a.data, [builder.extract_value(offs_v, band)], inbounds=True)
                builder.store(shuffle(q[k], q[k + 4], mask), builder.bitcast(ptr, vec.as_pointer()), align=4)
        return context.get_dummy_value()

    return sig, codegen


def _prefetch_codegen(typingctx: Any, arr: Any, o: Any) -> Any:
    sig = types.void(arr, o)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        a = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.bitcast(builder.gep(a.data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32])
        fn = builder.module.declare_intrinsic("llvm.prefetch", [ptr.type], fnty)
        builder.call(fn, [ptr, ir.Constant(i32, 1), ir.Constant(i32, 3), ir.Constant(i32, 1)])  # write, keep
        return context.get_dummy_value()

    return sig, codegen


#: ``prefetchw(arr, o)``: fetch the cache line of ``arr[o]`` for writing (a hint: never faults)
_prefetchw: Any = intrinsic(_prefetch_codegen)
#: ``transpose8(scr, so, out, offs)``: the 8 columns × 8 bands at ``scr[so : so+64]`` (column-major,
#: ``[8c + k]``) written as 8 columns of band ``k`` at ``out[offs[k] : offs[k]+8]``
_transpose8: Any = intrinsic(_transpose_codegen)

#: ``lerp8(src, i, sx, sy, ax, ay, dst, o)``: bands ``src[i : i+8]`` of the 2×2 support (the right
#: neighbour ``sx`` and the lower one ``sy`` floats further on) interpolated into ``dst[o : o+8]``;
#: ``lerp4``: four bands
#: ``…_nan``: the same, with the NaN test (the plain ones return False)
_lerp8 = intrinsic(_lerp_codegen(8, False))
_lerp4 = intrinsic(_lerp_codegen(4, False))
_lerp8_nan = intrinsic(_lerp_codegen(8, True))
_lerp4_nan = intrinsic(_lerp_codegen(4, True))


_jit = njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
#: the same, inlined into the caller (numba IR), so constant arguments specialise the body
_jit_inline = njit(inline="always", nogil=True, cache=True, error_model="numpy", boundscheck=False)


@_jit
def _fix_nan(src: Any, i: Any, nbp: int, rs: int, wx: Any, wy: Any, scr: Any, o8: int, o4: int, blk8: int,
             nb: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Recompute the NaN results of one pixel as the interpolated finite values over the finite weight."""
    n8 = nbp // 8
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for b in range(nb):
        j = (b // 8) * blk8 + o8 + b % 8 if b < 8 * n8 else o4 + b % 4
        if scr[j] == scr[j]:
            continue
        a00 = src[i + b]
        a01 = src[i + nbp + b]
        a10 = src[i + rs + b]
        a11 = src[i + rs + nbp + b]
        f00 = one if a00 == a00 else zero
        f01 = one if a01 == a01 else zero
        f10 = one if a10 == a10 else zero
        f11 = one if a11 == a11 else zero
        q00 = a00 if a00 == a00 else zero
        q01 = a01 if a01 == a01 else zero
        q10 = a10 if a10 == a10 else zero
        q11 = a11 if a11 == a11 else zero
        v0 = q00 + wx * (q01 - q00)
        v1 = q10 + wx * (q11 - q10)
        num = v0 + wy * (v1 - v0)
        w0 = f00 + wx * (f01 - f00)
        w1 = f10 + wx * (f11 - f10)
        w = w0 + wy * (w1 - w0)
        scr[j] = num / w if w >= np.float32(0.5) else np.float32(np.nan)


@_jit_inline
def _lerp_block(src: Any, nbp: int, rs: int, idx: Any, ax: Any, ay: Any, p0: int, n: int, scr: Any, blk8: int,
                nb: int, n8: int, has4: bool, check_nan: bool, out: Any, pf: Any,
                pf_lines: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Output pixels ``p0 … p0+n`` into ``scr``: eight-band groups at ``g·blk8 + 8c``, the last four bands
    at ``n8·blk8 + 4c``. Inlined where ``n8``, ``has4`` and ``check_nan`` are constants, so the group
    loop unrolls and the pixel loop keeps its values in registers."""
    k = 0
    line = 0
    for c in range(n):
        for _ in range(2):  # the block's output lines, fetched for writing while the block computes
            if line < pf_lines:
                _prefetchw(out, pf[k] + 16 * line)
                k += 1
                if k == nb:
                    k = 0
                    line += 1
        p = np.uint64(p0 + c)  # unsigned: no negative-index wraparound code per pixel
        i = np.int64(idx[p]) * nbp
        wx = ax[p]
        wy = ay[p]
        o8 = c * 8
        o4 = n8 * blk8 + c * 4
        if check_nan:
            bad = False
            for g in range(n8):
                bad |= _lerp8_nan(src, i + 8 * g, nbp, rs, wx, wy, scr, g * blk8 + o8)
            if has4:
                bad |= _lerp4_nan(src, i + 8 * n8, nbp, rs, wx, wy, scr, o4)
            if bad:
                _fix_nan(src, i, nbp, rs, wx, wy, scr, o8, o4, blk8, nb)
        else:
            for g in range(n8):
                _lerp8(src, i + 8 * g, nbp, rs, wx, wy, scr, g * blk8 + o8)
            if has4:
                _lerp4(src, i + 8 * n8, nbp, rs, wx, wy, scr, o4)


@_jit_inline
def _lerp_groups(src: Any, nbp: int, rs: int, idx: Any, ax: Any, ay: Any, p0: int, n: int, scr: Any, blk8: int,
                 nb: int, n8: int, has4: bool, check_nan: bool, out: Any, pf: Any,
                 pf_lines: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """:func:`_lerp_block` with ``check_nan`` a constant in each branch."""
    if check_nan:
        _lerp_block(src, nbp, rs, idx, ax, ay, p0, n, scr, blk8, nb, n8, has4, True, out, pf, pf_lines)
    else:
        _lerp_block(src, nbp, rs, idx, ax, ay, p0, n, scr, blk8, nb, n8, has4, False, out, pf, pf_lines)


@_jit_inline
def _lerp_any(src: Any, nbp: int, rs: int, idx: Any, ax: Any, ay: Any, p0: int, n: int, scr: Any, blk8: int,
              nb: int, check_nan: bool, out: Any, pf: Any,
              pf_lines: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """:func:`_lerp_block` with constant group counts for the paper's cameras' padded band counts
    (VNIR 24, SWIR 9 → 12); the group loop of any other count runs as a loop (each specialisation
    costs about a second of first-use compilation)."""
    if nbp == 24:
        _lerp_groups(src, nbp, rs, idx, ax, ay, p0, n, scr, blk8, nb, 3, False, check_nan, out, pf, pf_lines)
    elif nbp == 12:
        _lerp_groups(src, nbp, rs, idx, ax, ay, p0, n, scr, blk8, nb, 1, True, check_nan, out, pf, pf_lines)
    else:
        _lerp_groups(
            src, nbp, rs, idx, ax, ay, p0, n, scr, blk8, nb, nbp // 8, nbp % 8 != 0, check_nan, out, pf, pf_lines
        )


@_jit
def _store_block(scr: Any, blk8: int, nbp: int, n: int, dest: Any, out: Any, npix: int,
                 at: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Transpose the ``n`` columns of ``scr`` (layout of :func:`_lerp_block`) into the band planes of ``out``
    at ``at``: eight bands at a time through 8×8 register transposes, the last ``n % 8`` columns and
    the last four bands one value at a time."""
    nb = dest.size
    n8 = nbp // 8
    body = n // 8 * 8
    for g in range(n8):
        s = scr[g * blk8 : g * blk8 + 8 * n]
        b0 = 8 * g
        if b0 + 8 <= nb:
            o = (dest[b0] * npix + at, dest[b0 + 1] * npix + at, dest[b0 + 2] * npix + at,
                 dest[b0 + 3] * npix + at, dest[b0 + 4] * npix + at, dest[b0 + 5] * npix + at,
                 dest[b0 + 6] * npix + at, dest[b0 + 7] * npix + at)  # fmt: skip
            for c in range(0, body, 8):
                offs = (o[0] + c, o[1] + c, o[2] + c, o[3] + c, o[4] + c, o[5] + c, o[6] + c, o[7] + c)
                _transpose8(scr, g * blk8 + 8 * c, out, offs)
            for k in range(8):
                for c in range(body, n):
                    out[o[k] + c] = s[8 * c + k]
        else:
            for k in range(max(0, nb - b0)):
                q = out[dest[b0 + k] * npix + at : dest[b0 + k] * npix + at + n]
                for c in range(n):
                    q[c] = s[8 * c + k]
    if nbp % 8:
        s = scr[n8 * blk8 : n8 * blk8 + 4 * n]
        b0 = 8 * n8
        for k in range(max(0, min(4, nb - b0))):
            q = out[dest[b0 + k] * npix + at : dest[b0 + k] * npix + at + n]
            for c in range(n):
                q[c] = s[4 * c + k]


@_jit
def warp_bilinear_rows(
    src: Any,
    nbp: int,
    sw: int,
    idx: Any,
    ax: Any,
    ay: Any,
    r0: int,
    r1: int,
    cols: int,
    dest: Any,
    out: Any,
    npix: int,
    row0: int,
    scr: Any,
    check_nan: bool,
) -> None:  # pragma: no cover - compiled
    """Bilinear warp of output rows ``r0 … r1`` from a band-interleaved source into band planes.

    ``src`` is the flat (rows, ``sw``, ``nbp``) float32 source, ``nbp`` a multiple of 4; output
    pixel ``p = r·cols + c`` interpolates the 2×2 source pixels from flat pixel ``idx[p]`` with
    weights ``ax[p]``, ``ay[p]``. Band ``b < dest.size`` goes to plane ``dest[b]`` of the flat
    ``out`` (planes of ``npix`` pixels whose first row is output row ``row0``). ``scr``
    (a multiple of ``nbp`` floats; one output row is best: long runs per plane keep the stores at
    the memory's speed) holds one block of output columns in groups of eight bands (and a last
    group of four), group-major, which :func:`_store_block` transposes into ``out``. With
    ``check_nan``, a NaN result is recomputed as the interpolated finite values over the
    interpolated finite weight, NaN where that weight is below 0.5.
    """
    nb = dest.size
    rs = sw * nbp
    blk = scr.size // nbp  # output columns per block
    blk8 = blk * 8
    pf = np.empty(nb, np.int64)
    for r in range(r0, r1):
        base = r * cols
        ob = (r - row0) * cols
        for c0 in range(0, cols, blk):
            n = min(blk, cols - c0)
            for k in range(nb):
                pf[k] = dest[k] * npix + ob + c0
            _lerp_any(src, nbp, rs, idx, ax, ay, base + c0, n, scr, blk8, nb, check_nan, out, pf, n // 16 + 2)
            _store_block(scr, blk8, nbp, n, dest, out, npix, ob + c0)

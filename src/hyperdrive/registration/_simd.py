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


#: ``lerp8(src, i, sx, sy, ax, ay, dst, o)``: bands ``src[i : i+8]`` of the 2×2 support (the right
#: neighbour ``sx`` and the lower one ``sy`` floats further on) interpolated into ``dst[o : o+8]``;
#: ``lerp4``: four bands
#: ``…_nan``: the same, with the NaN test (the plain ones return False)
_lerp8 = intrinsic(_lerp_codegen(8, False))
_lerp4 = intrinsic(_lerp_codegen(4, False))
_lerp8_nan = intrinsic(_lerp_codegen(8, True))
_lerp4_nan = intrinsic(_lerp_codegen(4, True))


@njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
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
    (≥ cols·nbp floats) holds one output row in groups of eight bands (and a last group of four),
    group-major, which eight-plane (four-plane) loops transpose into ``out``. With ``check_nan``, a NaN result is recomputed as the
    interpolated finite values over the interpolated finite weight, NaN where that weight is
    below 0.5.
    """
    nb = dest.size
    rs = sw * nbp
    n8 = nbp // 8
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    nan = np.float32(np.nan)
    blk = scr.size // nbp  # output columns per block
    blk8 = blk * 8
    for r in range(r0, r1):
        base = r * cols
        ob = (r - row0) * cols
        for c0 in range(0, cols, blk):
            c1 = min(c0 + blk, cols)
            for c in range(c0, c1):
                p = np.uint64(base + c)  # unsigned: no negative-index wraparound code per pixel
                i = np.int64(idx[p]) * nbp
                wx = ax[p]
                wy = ay[p]
                bad = False
                o8 = (c - c0) * 8
                o4 = n8 * blk8 + (c - c0) * 4  # the last four bands (nbp % 8 == 4)
                if check_nan:
                    for g in range(n8):
                        bad |= _lerp8_nan(src, i + 8 * g, nbp, rs, wx, wy, scr, g * blk8 + o8)
                    if nbp % 8:
                        bad |= _lerp4_nan(src, i + 8 * n8, nbp, rs, wx, wy, scr, o4)
                else:
                    for g in range(n8):
                        _lerp8(src, i + 8 * g, nbp, rs, wx, wy, scr, g * blk8 + o8)
                    if nbp % 8:
                        _lerp4(src, i + 8 * n8, nbp, rs, wx, wy, scr, o4)
                if bad:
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
                        scr[j] = num / w if w >= half else nan
            n = c1 - c0
            at = ob + c0
            for g in range(n8):  # groups of eight bands: one interleaved read, eight plane rows
                s = scr[g * blk8 : g * blk8 + 8 * n]
                b0 = 8 * g
                if b0 + 8 <= nb:
                    q0 = out[dest[b0] * npix + at : dest[b0] * npix + at + n]
                    q1 = out[dest[b0 + 1] * npix + at : dest[b0 + 1] * npix + at + n]
                    q2 = out[dest[b0 + 2] * npix + at : dest[b0 + 2] * npix + at + n]
                    q3 = out[dest[b0 + 3] * npix + at : dest[b0 + 3] * npix + at + n]
                    q4 = out[dest[b0 + 4] * npix + at : dest[b0 + 4] * npix + at + n]
                    q5 = out[dest[b0 + 5] * npix + at : dest[b0 + 5] * npix + at + n]
                    q6 = out[dest[b0 + 6] * npix + at : dest[b0 + 6] * npix + at + n]
                    q7 = out[dest[b0 + 7] * npix + at : dest[b0 + 7] * npix + at + n]
                    for c in range(n):
                        q0[c] = s[8 * c]
                        q1[c] = s[8 * c + 1]
                        q2[c] = s[8 * c + 2]
                        q3[c] = s[8 * c + 3]
                        q4[c] = s[8 * c + 4]
                        q5[c] = s[8 * c + 5]
                        q6[c] = s[8 * c + 6]
                        q7[c] = s[8 * c + 7]
                else:
                    for k in range(max(0, nb - b0)):
                        q = out[dest[b0 + k] * npix + at : dest[b0 + k] * npix + at + n]
                        for c in range(n):
                            q[c] = s[8 * c + k]
            if nbp % 8:
                s = scr[n8 * blk8 : n8 * blk8 + 4 * n]
                b0 = 8 * n8
                if b0 + 4 <= nb:
                    q0 = out[dest[b0] * npix + at : dest[b0] * npix + at + n]
                    q1 = out[dest[b0 + 1] * npix + at : dest[b0 + 1] * npix + at + n]
                    q2 = out[dest[b0 + 2] * npix + at : dest[b0 + 2] * npix + at + n]
                    q3 = out[dest[b0 + 3] * npix + at : dest[b0 + 3] * npix + at + n]
                    for c in range(n):
                        q0[c] = s[4 * c]
                        q1[c] = s[4 * c + 1]
                        q2[c] = s[4 * c + 2]
                        q3[c] = s[4 * c + 3]
                else:
                    for k in range(max(0, nb - b0)):
                        q = out[dest[b0 + k] * npix + at : dest[b0 + k] * npix + at + n]
                        for c in range(n):
                            q[c] = s[4 * c + k]

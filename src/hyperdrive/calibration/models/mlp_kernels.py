"""Fused CPU kernels (numba) for training the per-pixel MLPs: ``LANES`` pixels per SIMD vector.

Every pixel owns an independent network, and all pixels of a tile see the same inputs in the same
order, so ``LANES`` = 16 pixels are laid side by side as the lanes of the innermost axis: one
multiply-add of the paper's network becomes one vector multiply-add for 16 pixels. A *group* of
pixels keeps its parameters in one flat float32 vector, layer after layer, weights then biases::

    W_k : (out_k, in_k, LANES)      b_k : (out_k, LANES)

and a training step (forward, the loss gradient of paper eq. 14, backward, Adam) runs as one fused
loop, ``BLOCK`` = 8 samples at a time so that every weight loaded serves 8 samples. A block's
activations stay in L1 between its forward and backward pass, and the mini-batch targets are read in
place through the shuffle order (no per-epoch gather), the next block's rows prefetched into L2. The torch trainer
(:mod:`~hyperdrive.calibration.models.mlp_train`) spends most of its time in element-wise passes and
op dispatch between small matrix products; here those passes are fused into the products.

Each lane runs exactly the same instruction sequence whatever its neighbours hold, so a pixel's
result does not depend on which group, or which lane, it is trained in.

Two numba settings matter for speed and are applied to these kernels only: array arguments are
declared non-aliasing (every caller passes distinct buffers: the kernels allocate their own
scratch, and :mod:`mlp_cpu` one array per state) so that LLVM keeps accumulators in
registers, and LLVM's SLP vectoriser (off by default in numba) is enabled while they compile, so the
fully unrolled lane loops become vector instructions. Compiled code is cached on disk.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from typing import Any

import numpy as np

from hyperdrive._extras import require_extra

require_extra("mlp")  # numba and llvmlite: a missing one is a MissingExtraError naming the extra

import numba  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba.core import cgutils, types  # noqa: E402
from numba.core import config as numba_config  # noqa: E402
from numba.core.compiler import Compiler  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

from hyperdrive.calibration.models.mlp_numpy import COS_CLAMP, NORM_EPS  # noqa: E402

__all__ = ["BLOCK", "LANES", "kernels"]

#: pixels per vector (two 256-bit registers of float32)
LANES = 16
#: samples processed together: each weight loaded from cache serves BLOCK samples
BLOCK = 8
_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_CLAMP = np.float32(COS_CLAMP)
_EPS_SQ = np.float32(NORM_EPS * NORM_EPS)


class _NoAliasCompiler(Compiler):
    """numba's default pipeline with every array argument marked ``noalias`` for LLVM."""

    def define_pipelines(self) -> list[Any]:
        self.state.flags.noalias = True
        pipelines: list[Any] = super().define_pipelines()
        return pipelines


def _jit(**options: Any) -> Any:
    return numba.njit(
        nogil=True, cache=True, error_model="numpy", fastmath={"contract"}, pipeline_class=_NoAliasCompiler, **options
    )


L = LANES
S = BLOCK
#: bytes between cache lines
_LINE = 64


def _prefetch_l2_typing(typingctx: Any, array: Any, row: Any, byte: Any) -> Any:
    """Hint the CPU to fetch the cache line at ``byte`` bytes into row ``row`` of ``array`` into L2.

    The mini-batch rows come in shuffled order, so the hardware prefetcher cannot see the next
    sample's targets coming; fetching them one block ahead hides the memory latency.
    """
    if not isinstance(array, types.Array):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        stride = cgutils.unpack_tuple(builder, ary.strides)[0]
        i64, i32 = ir.IntType(64), ir.IntType(32)
        offset = builder.add(builder.mul(args[1], stride), args[2])
        address = builder.inttoptr(builder.add(builder.ptrtoint(ary.data, i64), offset), ir.IntType(8).as_pointer())
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(8).as_pointer(), i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        # read, locality 2 (keep in L2), data cache
        builder.call(fn, [address, ir.Constant(i32, 0), ir.Constant(i32, 2), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(array, row, byte), codegen


_prefetch_l2: Any = intrinsic(_prefetch_l2_typing)


@_jit()
def _prefetch_rows(y, order, first):
    """Prefetch the target rows of the block starting at ``order[first]`` (nothing past the epoch)."""
    row_bytes = y.shape[1] * y.shape[2] * 4
    for q in range(first, min(first + S, order.shape[0])):
        for byte in range(0, row_bytes, _LINE):
            _prefetch_l2(y, order[q], byte)


@_jit()
def _forward_input(w, b, xb, dst, acc):
    """First layer: ``dst[j, s, :] = relu(b[j] + Σ_i w[j, i] · xb[s, i])``; xb (S, in) is shared by all lanes."""
    n_out, n_in = w.shape[0], w.shape[1]
    for j in range(n_out):
        for s in range(S):
            for lane in range(L):
                acc[s * L + lane] = b[j, lane]
        for i in range(n_in):
            for s in range(S):
                xi = xb[s, i]
                for lane in range(L):
                    acc[s * L + lane] += w[j, i, lane] * xi
        for s in range(S):
            for lane in range(L):
                dst[j, s, lane] = max(acc[s * L + lane], _ZERO)


@_jit()
def _forward(w, b, src, dst, acc):
    """Later layers: ``dst[j, s, :] = relu(b[j] + Σ_i w[j, i] · src[i, s])``; src (in, S, L), dst (out, S, L)."""
    n_out, n_in = w.shape[0], w.shape[1]
    for j in range(n_out):
        for s in range(S):
            for lane in range(L):
                acc[s * L + lane] = b[j, lane]
        for i in range(n_in):
            for s in range(S):
                for lane in range(L):
                    acc[s * L + lane] += w[j, i, lane] * src[i, s, lane]
        for s in range(S):
            for lane in range(L):
                dst[j, s, lane] = max(acc[s * L + lane], _ZERO)


@_jit()
def _bias_gradient(gb, delta):
    """``gb += Σ_s δ`` for one block; gb (out, L), delta (out, S, L)."""
    for j in range(delta.shape[0]):
        for lane in range(L):
            t = gb[j, lane]
            for s in range(S):
                t += delta[j, s, lane]
            gb[j, lane] = t


@_jit()
def _squared_error(out, y, s, lane, row):
    """``Σ_j (out[j, s, lane] − y[row, j, lane])²`` in float64: one sample's squared error in one lane."""
    e = 0.0
    for j in range(out.shape[0]):
        d = out[j, s, lane] - y[row, j, lane]
        e += d * d
    return e


@_jit()
def _backward(w, gw, gb, delta, src, dsrc, acc):
    """Accumulate ``gw += δ·srcᵀ``, ``gb += Σ_s δ`` and write ``dsrc = (wᵀδ) ⊙ [src > 0]``."""
    n_out, n_in = w.shape[0], w.shape[1]
    _bias_gradient(gb, delta)
    for j in range(n_out):
        for i in range(n_in):
            for lane in range(L):
                t = gw[j, i, lane]
                for s in range(S):
                    t += delta[j, s, lane] * src[i, s, lane]
                gw[j, i, lane] = t
    for i in range(n_in):
        for q in range(S * L):
            acc[q] = _ZERO
        for j in range(n_out):
            for s in range(S):
                for lane in range(L):
                    acc[s * L + lane] += w[j, i, lane] * delta[j, s, lane]
        for s in range(S):
            for lane in range(L):
                a = acc[s * L + lane]  # loaded unconditionally: a select, not a branch per lane
                dsrc[i, s, lane] = a if src[i, s, lane] > _ZERO else _ZERO


@_jit()
def _backward_input(gw, gb, delta, xb):
    """First layer: only the parameter gradients (the inputs need none)."""
    n_out, n_in = gw.shape[0], gw.shape[1]
    _bias_gradient(gb, delta)
    for j in range(n_out):
        for i in range(n_in):
            for lane in range(L):
                t = gw[j, i, lane]
                for s in range(S):
                    t += delta[j, s, lane] * xb[s, i]
                gw[j, i, lane] = t


@_jit()
def _cosines(out, y, ids, dot, p_sq):
    """Per (sample, lane): ``dot = p·t`` and ``p_sq = |p|²`` into (S·L,) buffers; returns nothing."""
    n_out = out.shape[0]
    for q in range(S * L):
        dot[q] = _ZERO
        p_sq[q] = _ZERO
    for j in range(n_out):
        for s in range(S):
            row = ids[s]
            for lane in range(L):
                p = out[j, s, lane]
                dot[s * L + lane] += p * y[row, j, lane]
                p_sq[s * L + lane] += p * p


@_jit()
def _loss_gradient(out, delta, y, t_sq, ids, weight, c_mse, c_sam, alpha, want_loss, loss, tmp):
    """``∂L/∂(pre-activation)`` of ``MSE + α·SAM`` at the output for one block (cf. ``mlp_step.loss_gradient``).

    out, delta : (n_out, S, L); y : (n, n_out, L) targets; t_sq : (n, L) ``|t|²``; ids : (S,) rows of
    y; weight : (S,) 1 for a sample, 0 for block padding; c_mse = 2/(n_out·batch); c_sam = −α/batch.
    With ``want_loss`` the per-sample loss ``SE/n_out + α·angle`` is added to ``loss`` (L,).
    """
    n_out = out.shape[0]
    dot, p_sq, ca, cb = tmp[0], tmp[1], tmp[2], tmp[3]
    _cosines(out, y, ids, dot, p_sq)
    for s in range(S):
        row = ids[s]
        w = weight[s]
        for lane in range(L):
            q = s * L + lane
            pt = p_sq[q] * t_sq[row, lane]
            norms = np.float32(math.sqrt(max(pt, _EPS_SQ)))
            cos = dot[q] / norms
            clamped = min(max(cos, -_CLAMP), _CLAMP)
            r = c_sam / np.float32(math.sqrt(_ONE - clamped * clamped))
            # d arccos(c)/dp = −(1 − c²)^(−½)·(t/norms − c·p/|p|²); no gradient where clamped or degenerate
            k = r if (clamped == cos) and (pt >= _EPS_SQ) else _ZERO
            ca[q] = (c_mse - k * cos / max(p_sq[q], _EPS_SQ)) * w
            cb[q] = (k / norms - c_mse) * w
            dot[q] = clamped
    if want_loss:
        for s in range(S):
            row = ids[s]
            if weight[s] > 0:
                for lane in range(L):
                    se = _squared_error(out, y, s, lane, row)
                    loss[lane] += se / n_out + alpha * math.acos(dot[s * L + lane])
    for j in range(n_out):
        for s in range(S):
            row = ids[s]
            for lane in range(L):
                p = out[j, s, lane]
                g = p * ca[s * L + lane] + cb[s * L + lane] * y[row, j, lane]
                delta[j, s, lane] = g if p > _ZERO else _ZERO


@_jit()
def _layer_offsets(sizes):
    """Start of every layer's weights in a group's parameter vector, the total length, and Σ out_k."""
    n_layers = sizes.shape[0] - 1
    starts = np.empty(n_layers + 1, np.int64)
    starts[0] = 0
    n_act = 0
    for k in range(n_layers):
        starts[k + 1] = starts[k] + (sizes[k + 1] * sizes[k] + sizes[k + 1]) * L
        n_act += sizes[k + 1]
    return starts, n_act


@_jit()
def _forward_block(theta, sizes, starts, xb, acts, acc):
    """All layers for one block; activations of layer k at rows ``Σ_{m<k} out_m …`` of acts (n_act, S, L)."""
    row = 0
    for k in range(sizes.shape[0] - 1):
        n_in, n_out = sizes[k], sizes[k + 1]
        o = starts[k]
        w = theta[o : o + n_out * n_in * L].reshape((n_out, n_in, L))
        b = theta[o + n_out * n_in * L : starts[k + 1]].reshape((n_out, L))
        if k == 0:
            _forward_input(w, b, xb, acts[0:n_out], acc)
        else:
            _forward(w, b, acts[row - n_in : row], acts[row : row + n_out], acc)
        row += n_out


@_jit()
def _gather_block(order, first, stop, x, xb, ids, weight):
    """Rows ``order[first:first+S]`` of a mini-batch ending at ``stop``; padding repeats the last row with weight 0."""
    for s in range(S):
        q = first + s
        live = q < stop
        row = order[q if live else stop - 1]
        ids[s] = row
        weight[s] = _ONE if live else _ZERO
        for i in range(x.shape[1]):
            xb[s, i] = x[row, i]


@_jit()
def _backward_block(theta, grad, sizes, starts, n_act, xb, acts, delta, acc):
    """Add one block's parameter gradients to ``grad``, from the output deltas down to the first layer."""
    row_end = n_act
    for k in range(sizes.shape[0] - 2, -1, -1):
        n_in, n_out = sizes[k], sizes[k + 1]
        o = starts[k]
        gw = grad[o : o + n_out * n_in * L].reshape((n_out, n_in, L))
        gb = grad[o + n_out * n_in * L : starts[k + 1]].reshape((n_out, L))
        row = row_end - n_out
        if k == 0:
            _backward_input(gw, gb, delta[row:row_end], xb)
        else:
            w = theta[o : o + n_out * n_in * L].reshape((n_out, n_in, L))
            _backward(w, gw, gb, delta[row:row_end], acts[row - n_in : row], delta[row - n_in : row], acc)
        row_end = row


@_jit()
def batch_gradient(theta, x, y, t_sq, order, start, stop, sizes, alpha, want_loss, loss, grad):
    """Gradient of the mini-batch ``order[start:stop]``'s summed pixel losses (paper eq. 14) into ``grad``.

    Shapes as in :func:`train_epoch`; ``grad`` (n_params·L,) float32 is overwritten. With ``want_loss``
    the per-sample losses are added to ``loss`` (L,) float64.
    """
    n_layers = sizes.shape[0] - 1
    n_out = sizes[n_layers]
    starts, n_act = _layer_offsets(sizes)
    acts = np.empty((n_act, S, L), np.float32)
    delta = np.empty((n_act, S, L), np.float32)
    acc = np.empty(S * L, np.float32)
    tmp = np.empty((4, S * L), np.float32)
    xb = np.empty((S, sizes[0]), np.float32)
    ids = np.empty(S, np.int64)
    weight = np.empty(S, np.float32)
    # MSE over bands and samples, SAM averaged over samples: per-sample factors of the batch mean
    c_mse = np.float32(2.0 / (n_out * (stop - start)))
    c_sam = np.float32(-alpha / (stop - start))
    grad[:] = 0.0
    for first in range(start, stop, S):
        _prefetch_rows(y, order, first + S)
        _gather_block(order, first, stop, x, xb, ids, weight)
        _forward_block(theta, sizes, starts, xb, acts, acc)
        out = acts[n_act - n_out :]
        _loss_gradient(out, delta[n_act - n_out :], y, t_sq, ids, weight, c_mse, c_sam, alpha, want_loss, loss, tmp)
        _backward_block(theta, grad, sizes, starts, n_act, xb, acts, delta, acc)


@_jit()
def train_epoch(theta, m1, m2, x, y, t_sq, order, sizes, batch, alpha, lr, step, want_loss, loss):
    """One epoch of mini-batch Adam on ``MSE + α·SAM`` for one group of LANES pixels.

    Parameters
    ----------
    theta, m1, m2 : (n_params·L,) float32
        Parameters and Adam moments of the group (updated in place).
    x : (n, n_in) float32
        Standardised inputs, shared by the lanes.
    y : (n, n_out, L) float32
        Targets [normalised counts]; t_sq : (n, L) float32, ``|target|²`` per sample and lane.
    order : (n,) int64
        The epoch's shuffle: mini-batch ``m`` holds samples ``order[m·batch : (m+1)·batch]``.
    sizes : (n_layers+1,) int64
        Layer widths ``(n_in, h₁, …, n_out)``.
    batch, alpha, lr, step
        Mini-batch size, SAM weight, Adam step size, and Adam steps taken before this epoch.
    want_loss : bool
        Accumulate the per-sample training loss into ``loss`` (L,) float64.

    Returns
    -------
    int
        Adam steps taken after this epoch.
    """
    n = order.shape[0]
    grad = np.empty(theta.shape[0], np.float32)
    beta1, beta2, eps = 0.9, 0.999, 1e-8
    for start in range(0, n, batch):
        batch_gradient(theta, x, y, t_sq, order, start, min(n, start + batch), sizes, alpha, want_loss, loss, grad)
        # Adam, torch.optim.Adam's arithmetic: m̂/(√v̂ + ε) with the bias corrections folded in
        step += 1
        root_bc2 = np.float32(math.sqrt(1.0 - beta2**step))
        scaled_lr = np.float32(lr / (1.0 - beta1**step))
        for q in range(theta.shape[0]):
            g = grad[q]
            m1[q] += (g - m1[q]) * np.float32(1.0 - beta1)
            m2[q] = m2[q] * np.float32(beta2) + np.float32(1.0 - beta2) * g * g
            theta[q] -= scaled_lr * m1[q] / (np.float32(math.sqrt(m2[q])) / root_bc2 + np.float32(eps))
    return step


@_jit()
def eval_loss(theta, x, y, t_sq, sizes, alpha, loss):
    """Per-lane loss ``MSE + α·mean SAM`` (``mlp_core.pixel_loss``) of a group on (x, y) into ``loss`` (L,) float64."""
    n = x.shape[0]
    n_layers = sizes.shape[0] - 1
    n_out = sizes[n_layers]
    starts, n_act = _layer_offsets(sizes)
    acts = np.empty((n_act, S, L), np.float32)
    acc = np.empty(S * L, np.float32)
    dot = np.empty(S * L, np.float32)
    p_sq = np.empty(S * L, np.float32)
    xb = np.empty((S, sizes[0]), np.float32)
    ids = np.empty(S, np.int64)
    weight = np.empty(S, np.float32)
    order = np.arange(n)
    se = np.zeros(L)
    angle = np.zeros(L)
    for first in range(0, n, S):
        _gather_block(order, first, n, x, xb, ids, weight)
        _forward_block(theta, sizes, starts, xb, acts, acc)
        out = acts[n_act - n_out :]
        _cosines(out, y, ids, dot, p_sq)
        for s in range(S):
            if weight[s] > 0:
                row = ids[s]
                for lane in range(L):
                    se[lane] += _squared_error(out, y, s, lane, row)
                    norms = math.sqrt(max(p_sq[s * L + lane] * t_sq[row, lane], _EPS_SQ))
                    angle[lane] += math.acos(min(max(dot[s * L + lane] / norms, -_CLAMP), _CLAMP))
    for lane in range(L):
        loss[lane] = se[lane] / (n_out * n) + alpha * angle[lane] / n


_SIGNATURES = {
    "batch_gradient": "void(float32[::1], float32[:, ::1], float32[:, :, ::1], float32[:, ::1], int64[::1], int64, "
    "int64, int64[::1], float64, boolean, float64[::1], float32[::1])",
    "train_epoch": "int64(float32[::1], float32[::1], float32[::1], float32[:, ::1], float32[:, :, ::1], "
    "float32[:, ::1], int64[::1], int64[::1], int64, float64, float64, int64, boolean, float64[::1])",
    "eval_loss": "void(float32[::1], float32[:, ::1], float32[:, :, ::1], float32[:, ::1], int64[::1], float64, "
    "float64[::1])",
}
_compile_lock = threading.Lock()
_compiled = False


@contextmanager
def _slp_vectorizer() -> Any:
    # numba reads the setting each time it optimises a module; it is off by default because it
    # lengthens compilation, which the on-disk cache makes a one-off cost
    old = getattr(numba_config, "SLP_VECTORIZE")  # noqa: B009 (not visible to type checkers)
    setattr(numba_config, "SLP_VECTORIZE", 1)  # noqa: B010
    try:
        yield
    finally:
        setattr(numba_config, "SLP_VECTORIZE", old)  # noqa: B010


def kernels() -> dict[str, Any]:
    """``{"train_epoch", "eval_loss", "batch_gradient"}`` kernels, compiled (or loaded from numba's
    on-disk cache) on first use, for exactly the argument types of their docstrings."""
    global _compiled
    found = {"train_epoch": train_epoch, "eval_loss": eval_loss, "batch_gradient": batch_gradient}
    with _compile_lock:
        if not _compiled:
            with _slp_vectorizer():
                for name, kernel in found.items():
                    kernel.compile(_SIGNATURES[name])
            for kernel in found.values():
                kernel.disable_compile()
            _compiled = True
    return found

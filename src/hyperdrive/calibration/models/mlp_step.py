"""One training step of the batched per-pixel MLPs: cached forward, loss gradient, hand-written backward.

Used by :mod:`~hyperdrive.calibration.models.mlp_train`; layouts as in
:mod:`~hyperdrive.calibration.models.mlp_core` (activations ``(pixels, features, batch)``). The loss
is the paper's eq. 14, ``MSE + α·SAM``; its gradient is written out rather than left to autograd
(checked against autograd in the tests).
"""

from __future__ import annotations

import functools

from hyperdrive._extras import require_extra

require_extra("gpu")  # torch: a missing one is a MissingExtraError naming the extra

import torch  # noqa: E402

from hyperdrive.calibration.models.mlp_numpy import COS_CLAMP, NORM_EPS  # noqa: E402

__all__ = ["StepBuffers", "backward", "const_tensor", "forward_cached", "loss_gradient"]


class StepBuffers:
    """Activations ``(P, out_k, batch)`` and the output gradient of one step, reused every step."""

    def __init__(self, shapes: list[tuple[int, ...]], n: int, batch: int, device: torch.device) -> None:
        n_layers = len(shapes) // 2
        self.acts = [torch.empty((n, s[0], batch), dtype=torch.float32, device=device) for s in shapes[:n_layers]]
        self.grad_out = torch.empty_like(self.acts[-1])
        self.grad_hidden = _hidden_plan(self.acts, self.grad_out)


def _hidden_plan(acts: list[torch.Tensor], grad_out: torch.Tensor) -> list[torch.Tensor]:
    """Buffers for :func:`backward`'s hidden-layer gradients, carved out of buffers no longer read.

    ``backward`` computes ``hidden[k-1]`` at layer ``k`` (from the last layer down) from ``hidden[k]``
    (``grad_out`` at the last layer) and ``acts[k-1]``; from then on it reads neither ``acts[k…]``
    nor ``grad_out``, nor any earlier ``hidden``. Reusing those keeps a step's buffers smaller (in cache).
    """
    n_layers = len(acts)
    bases = [*acts, grad_out]
    base_of: list[int] = [0] * (n_layers - 1)
    hidden: list[torch.Tensor] = [grad_out] * (n_layers - 1)
    for k in range(n_layers - 1, 0, -1):
        busy = {*range(k), n_layers if k == n_layers - 1 else base_of[k]}
        need = acts[k - 1].numel()
        free = [j for j in range(len(bases)) if j not in busy and bases[j].numel() >= need]
        if free:
            base_of[k - 1] = min(free, key=lambda j: bases[j].numel())
        else:
            bases.append(torch.empty_like(acts[k - 1]))
            base_of[k - 1] = len(bases) - 1
        hidden[k - 1] = bases[base_of[k - 1]].view(-1)[:need].view(acts[k - 1].shape)
    return hidden


def forward_cached(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    x: torch.Tensor,
    *,
    out: list[torch.Tensor] | None = None,
) -> list[torch.Tensor]:
    """:func:`~mlp_core.forward` keeping every layer's ReLU output for the backward pass.

    Parameters
    ----------
    weights, biases : lists of (P, out_k, in_k) and (P, out_k) tensors
    x : (n, n_in) tensor
        Shared inputs.
    out : list of (P, out_k, n) tensors, optional
        Preallocated activation buffers (written in place).

    Returns
    -------
    list of (P, out_k, n) tensors
        ReLU outputs of every layer.
    """
    n_pixels, h1, n_in = weights[0].shape
    n = x.shape[0]
    if out is None:
        out = [torch.empty((n_pixels, w.shape[1], n), dtype=x.dtype, device=x.device) for w in weights]
    torch.addmm(
        biases[0].reshape(n_pixels * h1, 1), weights[0].reshape(n_pixels * h1, n_in), x.T, out=out[0].view(-1, n)
    )
    out[0].relu_()
    for k in range(1, len(weights)):
        torch.baddbmm(biases[k][:, :, None], weights[k], out[k - 1], out=out[k]).relu_()
    return out


def loss_gradient(
    pred: torch.Tensor,
    target: torch.Tensor,
    target_sq: torch.Tensor,
    *,
    alpha: float,
    want_loss: bool = False,
    out: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Gradient of ``Σ_pixels pixel_loss`` (eqs. 12–14) with respect to the output layer's *pre-activation*.

    Written out rather than left to autograd: the gradient of ``MSE + α·SAM`` with respect to the
    prediction is a per-spectrum combination ``a·pred + b·target``, a handful of passes over
    ``(P, B, n)`` where autograd takes about twenty.

    Parameters
    ----------
    pred, target : (P, B, n) tensors
        ReLU outputs and targets [normalised counts].
    target_sq : (P, n) tensor
        ``|target|²`` per spectrum.
    alpha : float
        SAM weight.
    want_loss : bool
        Also return the per-pixel loss (P,).
    out : (P, B, n) tensor, optional
        Buffer for the gradient.

    Returns
    -------
    grad : (P, B, n) tensor
        ``∂L/∂pred`` masked by the output ReLU (zero where ``pred == 0``).
    loss : (P,) tensor or None
    """
    _, n_bands, n = pred.shape
    c_mse = 2.0 / (n_bands * n)
    loss = (pred - target).square().mean(dim=(1, 2)) if want_loss else None
    grad = torch.empty_like(pred) if out is None else out
    if alpha == 0.0:
        torch.sub(pred, target, out=grad).mul_(c_mse)
    else:
        # the per-spectrum (P, n) coefficients are a few dozen tiny ops, so each is written to avoid
        # temporaries and Python-number operands (each costs a conversion op): the arithmetic is
        # exactly that of ``norms = sqrt(clamp(|p|²|t|²))``, ``cos = dot / norms``, …, below
        dd = (pred.dtype, pred.device)
        torch.mul(pred, target, out=grad)
        cos = grad.sum(dim=1)  # the dot product, divided in place below
        torch.mul(pred, pred, out=grad)
        p_sq = grad.sum(dim=1)
        pt = p_sq * target_sq
        norms = pt.clamp_min(NORM_EPS**2).sqrt_()
        cos.div_(norms)
        clamped = cos.clamp(-COS_CLAMP, COS_CLAMP)
        # |cos| <= COS_CLAMP exactly where the clamp leaves cos unchanged (false for NaN in both)
        live = torch.eq(clamped, cos).logical_and_(pt >= NORM_EPS**2)
        # d arccos(c)/d pred = −(1 − c²)^(−½) · (target/norms − c·pred/|pred|²)
        r = torch.mul(clamped, clamped)
        torch.sub(const_tensor(1.0, *dd), r, out=r).rsqrt_().mul_(const_tensor(-(alpha / n), *dd))
        k = torch.where(live, r, const_tensor(0.0, *dd))
        a = torch.mul(k, cos).div_(p_sq.clamp_min_(NORM_EPS**2))
        torch.sub(const_tensor(c_mse, *dd), a, out=a)
        b = k.div_(norms).sub_(const_tensor(c_mse, *dd))
        torch.mul(pred, a[:, None, :], out=grad).addcmul_(b[:, None, :], target)
        if loss is not None:
            loss = loss + alpha * torch.arccos(clamped).mean(dim=1)
    torch.ops.aten.threshold_backward.grad_input(grad, pred, 0.0, grad_input=grad)
    return grad, loss


@functools.lru_cache(maxsize=64)
def const_tensor(value: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A 0-dim tensor holding ``value`` (read only): an operand of that dtype needs no conversion."""
    return torch.tensor(value, dtype=dtype, device=device)


def backward(
    weights: list[torch.Tensor],
    acts: list[torch.Tensor],
    x: torch.Tensor,
    grad_out: torch.Tensor,
    *,
    out: list[torch.Tensor] | None = None,
    hidden: list[torch.Tensor] | None = None,
) -> list[torch.Tensor]:
    """Parameter gradients (weights then biases) from the output pre-activation gradient.

    Parameters
    ----------
    weights : list of (P, out_k, in_k) tensors
    acts : list of (P, out_k, n) ReLU outputs from :func:`forward_cached`
    x : (n, n_in) shared inputs
    grad_out : (P, n_out, n) gradient at the output pre-activation (not modified unless ``hidden``
        shares its memory)
    out : list of tensors shaped like the weights then the biases, optional
        Buffers the gradients are written into.
    hidden : list of tensors shaped like ``acts[:-1]``, optional
        Buffers for the gradients at the hidden layers (fresh buffers every step cost page faults).
        ``hidden[k-1]`` is written at layer ``k``, after the last read of ``acts[k…]``, of
        ``grad_out`` (for ``k`` below the last layer) and of ``hidden[k+1…]``, so it may share
        memory with those (as :class:`_StepBuffers` arranges); ``grad_out`` is then overwritten.

    Returns
    -------
    list of tensors
        ``∂L/∂W_k`` (P, out_k, in_k) for every layer, then ``∂L/∂b_k`` (P, out_k).
    """
    n_layers = len(weights)
    if out is None:
        out = [torch.empty_like(w) for w in weights] + [
            torch.empty(w.shape[:2], dtype=w.dtype, device=w.device) for w in weights
        ]
    g = grad_out
    for k in range(n_layers - 1, 0, -1):
        torch.bmm(g, acts[k - 1].transpose(1, 2), out=out[k])
        torch.sum(g, dim=2, out=out[n_layers + k])
        # a contiguous transposed copy of the (small) weights: bmm on the transposed view writes a
        # transposed result and copies it back, which costs more than the product itself
        g = torch.bmm(weights[k].transpose(1, 2).contiguous(), g, out=None if hidden is None else hidden[k - 1])
        torch.ops.aten.threshold_backward.grad_input(g, acts[k - 1], 0.0, grad_input=g)
    n_pixels, h1, n = g.shape
    torch.mm(g.view(n_pixels * h1, n), x, out=out[0].view(n_pixels * h1, x.shape[1]))
    torch.sum(g, dim=2, out=out[n_layers])
    return out

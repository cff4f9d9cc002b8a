"""BatchNorm + ReLU (+ max over points) of PointNet's shared per-point layers as numba CPU kernels.

On the CPU half of a training step of the channels-last model is spent outside the matrix products, in
memory-bound passes over ``[B·N, C]`` activations (up to 512 MB each at batch 32 × 2,048 points): the bias
copy of ``addmm``, BatchNorm's statistics and normalisation, the ReLU, the max-pool's comparisons, and the
same again backwards. :func:`bn_relu_pool` does the work of ``relu(batch_norm(y + bias))`` and its max over
the points in two passes forward and two backward:

- the bias of the linear layer is folded into the BatchNorm mean (in training the batch mean absorbs it; in
  evaluation ``running_mean - bias`` is the mean of ``y``), so the product runs as ``mm`` without it;
- when only the max over the points is wanted (the last layer of a T-Net, the classifier's trunk), the
  normalised tensor is never written: ``max_n relu(a·y + c)`` is ``relu(a·max_n y + c)`` for ``a > 0`` and
  ``relu(a·min_n y + c)`` for ``a < 0``, and the backward pass starts from ``B × C`` point gradients.

Its slow, obvious twin is the composition ``relu(F.batch_norm(y + bias))`` followed by the max (the model's
unfused path); ``tests/baselines/test_pointnet.py`` compares outputs, gradients and running statistics.
Differences from the twin: floating-point rounding only, and on exact ties of a positive maximum the gradient
goes to the first point (the twin's ``_PointMax`` gives it to every tied point).
"""

import numpy as np
import torch
from numba import njit
from torch import Tensor, nn

__all__ = ["bn_relu_pool", "fusable"]


@njit(cache=True, nogil=True)
def _stats(y, points, extrema):
    """Per-channel sums and sums of squares of ``y [M, C]`` (float64), and, if ``extrema``, the max / min over
    the points of each cloud (rows ``b·points ..``) with their first point index."""
    m, c = y.shape
    b_n = m // points
    s = np.zeros(c)
    q = np.zeros(c)
    e = b_n if extrema else 0
    hi = np.empty((e, c), y.dtype)
    lo = np.empty((e, c), y.dtype)
    ihi = np.zeros((e, c), np.int64)
    ilo = np.zeros((e, c), np.int64)
    for b in range(b_n):
        if extrema:
            hi[b] = y[b * points]
            lo[b] = y[b * points]
        for n in range(points):
            row = y[b * points + n]
            for k in range(c):
                v = row[k]
                s[k] += v
                q[k] += v * v
            if extrema:
                for k in range(c):
                    v = row[k]
                    if v > hi[b, k]:
                        hi[b, k] = v
                        ihi[b, k] = n
                    if v < lo[b, k]:
                        lo[b, k] = v
                        ilo[b, k] = n
    return s, q, hi, lo, ihi, ilo


@njit(cache=True, nogil=True)
def _apply(y, scale, shift, points, pool, out):
    """``out[:] = max(y·scale + shift, 0)`` ``[M, C]`` and, if ``pool``, its max over each cloud's points with
    the first point index. (``out`` comes from numpy, on huge pages: numba's own allocations are not, and their
    page faults cost more than the pass.)"""
    m, c = y.shape
    b_n = m // points
    e = b_n if pool else 0
    pmax = np.zeros((e, c), y.dtype)
    pidx = np.zeros((e, c), np.int64)
    zero = y[0, 0] * 0
    for b in range(b_n):
        for n in range(points):
            yr, o = y[b * points + n], out[b * points + n]
            for k in range(c):
                t = yr[k] * scale[k] + shift[k]
                o[k] = t if t > zero else zero
            if pool:
                for k in range(c):
                    if o[k] > pmax[b, k]:
                        pmax[b, k] = o[k]
                        pidx[b, k] = n
    return pmax, pidx


@njit(cache=True, nogil=True)
def _backward(y, gout, gpool, pidx, points, mean, inv, gamma, scale, shift, training, dy):
    """Gradients of ``relu(batch_norm(y))`` (and its max): ``dy [M, C]`` (written in place), ``dgamma``,
    ``dbeta``, ``sum_m dy``.

    ``gout [M, C]`` (or ``[0, C]``: the dense output unused), ``gpool [B, C]`` at points ``pidx`` (or
    ``[0, C]``). A gradient passes where the output is positive (as the ReLU's)."""
    m, c = y.shape
    dense = gout.shape[0] == m
    dbeta = np.zeros(c)
    dgamma = np.zeros(c)
    zero = y[0, 0] * 0
    if dense:
        for r in range(m):
            yr, gr = y[r], gout[r]
            for k in range(c):
                v = yr[k]
                g = gr[k] if v * scale[k] + shift[k] > zero else zero
                dbeta[k] += g
                dgamma[k] += g * ((v - mean[k]) * inv[k])
    for b in range(gpool.shape[0]):
        for k in range(c):
            v = y[b * points + pidx[b, k], k]
            if v * scale[k] + shift[k] > 0:
                dbeta[k] += gpool[b, k]
                dgamma[k] += gpool[b, k] * ((v - mean[k]) * inv[k])
    a = np.empty(c, y.dtype)  # gamma / sigma
    k1 = np.zeros(c, y.dtype)  # a · mean(dout)
    k2 = np.zeros(c, y.dtype)  # a · mean(dout · xhat) / sigma
    for k in range(c):
        a[k] = gamma[k] * inv[k]
        if training:
            k1[k] = a[k] * dbeta[k] / m
            k2[k] = a[k] * dgamma[k] / m * inv[k]
    dbias = np.zeros(c)
    for r in range(m):
        yr, d = y[r], dy[r]
        if dense:
            gr = gout[r]
            for k in range(c):
                v = yr[k]
                g = gr[k] if v * scale[k] + shift[k] > zero else zero
                d[k] = a[k] * g - k1[k] - (v - mean[k]) * k2[k]
        else:
            for k in range(c):
                d[k] = -k1[k] - (yr[k] - mean[k]) * k2[k]
        for k in range(c):
            dbias[k] += d[k]
    for b in range(gpool.shape[0]):
        for k in range(c):
            r = b * points + pidx[b, k]
            if y[r, k] * scale[k] + shift[k] > zero:
                extra = a[k] * gpool[b, k]
                dy[r, k] += extra
                dbias[k] += extra
    return dgamma, dbeta, dbias


class _BNReLUPool(torch.autograd.Function):
    @staticmethod
    def forward(ctx, y, bias, gamma, beta, bn, points, dense, pool):
        yn = y.detach().numpy()
        m = yn.shape[0]
        dt = yn.dtype
        extrema = pool and not dense
        if bn.training:
            s, q, hi, lo, ihi, ilo = _stats(yn, points, extrema)
            mean = s / m
            var = np.maximum(q / m - mean * mean, 0.0)
            with torch.no_grad():
                bn.num_batches_tracked += 1
                f = 1.0 / float(bn.num_batches_tracked) if bn.momentum is None else bn.momentum
                shifted = torch.tensor(mean, dtype=bn.running_mean.dtype)  # a copy: ``mean`` is used below
                if bias is not None:
                    shifted += bias.detach()
                bn.running_mean.mul_(1 - f).add_(shifted, alpha=f)
                unbiased = torch.from_numpy(var * (m / max(m - 1, 1))).to(bn.running_var.dtype)
                bn.running_var.mul_(1 - f).add_(unbiased, alpha=f)
        else:
            mean = bn.running_mean.detach().double()
            if bias is not None:
                mean = mean - bias.detach().double()
            mean, var = mean.numpy(), bn.running_var.detach().double().numpy()
            if extrema:
                _, _, hi, lo, ihi, ilo = _stats(yn, points, True)
        inv = 1.0 / np.sqrt(var + bn.eps)
        g = gamma.detach().double().numpy()
        scale = (g * inv).astype(dt)
        shift = (beta.detach().double().numpy() - g * inv * mean).astype(dt)
        b_n = m // points
        if dense:
            out = np.empty_like(yn)
            pooled, pidx = _apply(yn, scale, shift, points, pool, out)
        else:
            up = scale > 0
            pidx = np.where(up, ihi, ilo)
            pooled = np.maximum(np.where(up, hi, lo) * scale + shift, 0).astype(dt)
            out = np.empty((0, yn.shape[1]), dt)
        ctx.save_for_backward(y)
        ctx.arrays = (pidx, mean.astype(dt), inv.astype(dt), g.astype(dt), scale, shift)
        ctx.points, ctx.training, ctx.has_bias = points, bn.training, bias is not None
        ctx.set_materialize_grads(False)
        pooled_t = torch.from_numpy(pooled) if pool else y.new_empty(b_n, 0)
        return torch.from_numpy(out), pooled_t

    @staticmethod
    def backward(ctx, gout, gpool):
        (y,) = ctx.saved_tensors
        pidx, mean, inv, g, scale, shift = ctx.arrays
        yn = y.detach().numpy()
        empty = np.empty((0, yn.shape[1]), yn.dtype)
        go = empty if gout is None else gout.contiguous().numpy()
        gp = empty if gpool is None or gpool.shape[1] == 0 else gpool.contiguous().numpy()
        dy = np.empty_like(yn)
        dgamma, dbeta, dbias = _backward(yn, go, gp, pidx, ctx.points, mean, inv, g, scale, shift, ctx.training, dy)
        t = y.dtype
        return (torch.from_numpy(dy), torch.from_numpy(dbias).to(t) if ctx.has_bias else None,
                torch.from_numpy(dgamma).to(t), torch.from_numpy(dbeta).to(t), None, None, None, None)


def fusable(y: Tensor, bn: nn.Module) -> bool:
    """Whether :func:`bn_relu_pool` takes this layer: a plain ``BatchNorm1d`` with running statistics, on CPU,
    float32 or float64, outside autocast (elsewhere the model's composition runs)."""
    return (type(bn) is nn.BatchNorm1d and bn.affine and bn.track_running_stats and y.device.type == "cpu"
            and y.dtype in (torch.float32, torch.float64) and not torch.is_autocast_enabled("cpu"))


def bn_relu_pool(
    y: Tensor, bias: Tensor | None, bn: nn.BatchNorm1d, points: int, dense: bool = True, pool: bool = False
) -> tuple[Tensor | None, Tensor | None]:
    """``relu(bn(y + bias))`` and its max over each cloud's points, fused (see the module docstring).

    Args:
        y: ``[B·N, C]`` contiguous products of a per-point linear layer without its bias (rows cloud by cloud).
        bias: ``[C]`` the layer's bias (folded into the mean), or ``None`` when ``y`` already holds it.
        bn: the layer's BatchNorm (its mode, running statistics and momentum are used and updated as
            ``nn.BatchNorm1d`` does).
        points: ``N``.
        dense: return the ``[B·N, C]`` output (else ``None``, and it is never written).
        pool: return the ``[B, C]`` max over the points (else ``None``).

    Returns:
        ``(out [B·N, C] or None, pooled [B, C] or None)``.
    """
    if not (dense or pool):
        raise ValueError("bn_relu_pool: ask for the dense output, the pooled one or both")
    if y.dim() != 2 or y.shape[0] % points:
        raise ValueError(f"bn_relu_pool: y must be [B*N, C] with N = {points}, got {list(y.shape)}")
    out, pooled = _BNReLUPool.apply(y.contiguous(), bias, bn.weight, bn.bias, bn, points, dense, pool)
    return (out if dense else None), (pooled if pool else None)

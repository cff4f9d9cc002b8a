"""The fused BatchNorm + ReLU + max kernels against their twin, the composition of torch ops."""

import pytest
import torch
from torch import nn

from baselines.pointnet.fused import bn_relu_pool, fusable
from baselines.pointnet.model import PointNetCfg, build_model

B, N, CIN, C = 3, 40, 5, 7


def _pair(dtype, momentum=0.3):
    """Two equal BatchNorms with random affine parameters and running statistics."""
    torch.manual_seed(1)
    a = nn.BatchNorm1d(C, eps=1e-3, momentum=momentum).to(dtype)
    with torch.no_grad():
        a.weight.copy_(torch.randn(C))  # some negative: the pooled-only path takes the min for those
        a.bias.copy_(torch.randn(C))
        a.running_mean.copy_(torch.randn(C))
        a.running_var.copy_(torch.rand(C) + 0.5)
    b = nn.BatchNorm1d(C, eps=1e-3, momentum=momentum).to(dtype)
    b.load_state_dict(a.state_dict())
    return a, b


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("dense,pool", [(True, False), (True, True), (False, True)])
@pytest.mark.parametrize("momentum", [0.3, None])
def test_matches_composition(dtype, training, dense, pool, momentum):
    bn_fused, bn_twin = _pair(dtype, momentum)
    bn_fused.train(training)
    bn_twin.train(training)
    assert bn_fused.weight.min() < 0 < bn_fused.weight.max()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(B * N, CIN, generator=g, dtype=dtype)
    w = torch.randn(C, CIN, generator=g, dtype=dtype, requires_grad=True)
    bias = torch.randn(C, generator=g, dtype=dtype, requires_grad=True)
    w_out = torch.randn(B * N, C, generator=g, dtype=dtype)
    w_pool = torch.randn(B, C, generator=g, dtype=dtype)
    results = []
    for bn in (bn_fused, bn_twin):
        if bn is bn_fused:
            out, pooled = bn_relu_pool(x @ w.t(), bias, bn, N, dense, pool)
            assert (out is None) != dense and (pooled is None) != pool
        else:
            out = torch.relu(bn(x @ w.t() + bias))
            pooled = out.view(B, N, C).amax(1)
        loss = (out * w_out).sum() if dense else 0
        loss = loss + ((pooled * w_pool).sum() if pool else 0)
        grads = torch.autograd.grad(loss, [w, bias, bn.weight, bn.bias])
        results.append((out if dense else None, pooled if pool else None, grads,
                        bn.running_mean.clone(), bn.running_var.clone(), int(bn.num_batches_tracked)))
    tol = {"rtol": 1e-9, "atol": 1e-10} if dtype == torch.float64 else {"rtol": 1e-4, "atol": 1e-5}
    (o1, p1, g1, m1, v1, n1), (o2, p2, g2, m2, v2, n2) = results
    if dense:
        torch.testing.assert_close(o1, o2, **tol)
    if pool:
        torch.testing.assert_close(p1, p2, **tol)
    for name, a, b in zip(["weight", "bias", "bn.weight", "bn.bias"], g1, g2, strict=True):
        torch.testing.assert_close(a, b, **tol, msg=name)
    torch.testing.assert_close(m1, m2, **tol)
    torch.testing.assert_close(v1, v2, **tol)
    assert n1 == n2


def test_bias_none_and_bad_shapes():
    bn_fused, bn_twin = _pair(torch.float64)
    y = torch.randn(B * N, C, dtype=torch.float64)
    out, _ = bn_relu_pool(y, None, bn_fused, N)
    torch.testing.assert_close(out, torch.relu(bn_twin(y)), rtol=1e-9, atol=1e-10)
    with pytest.raises(ValueError, match="N = 7"):
        bn_relu_pool(y, None, bn_fused, 7)
    with pytest.raises(ValueError, match="ask for"):
        bn_relu_pool(y, None, bn_fused, N, dense=False, pool=False)


def test_fusable_only_where_it_runs():
    bn = nn.BatchNorm1d(C)
    y = torch.randn(4, C)
    assert fusable(y, bn) and not fusable(y.half(), bn)
    assert not fusable(y, nn.SyncBatchNorm(C)) and not fusable(y, nn.BatchNorm1d(C, affine=False))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert not fusable(y, bn)


@pytest.mark.parametrize("task", ["cls", "seg"])
def test_model_float32_as_trained(task):
    """The whole model in float32, as trained, against the unfused model in float64: outputs, gradients and
    running statistics after a step, each no farther from the float64 values than the unfused float32 model's
    (the fused kernels accumulate in float64; the unfused model is off by up to ~1 % in float32 gradients)."""

    def step(fused, dtype):
        torch.manual_seed(5)
        cfg = PointNetCfg(width=0.25, fused=fused, dropout_cls=0, dropout_seg=0)
        net = build_model(task, cfg, 4, 9).to(dtype).train()
        x = torch.rand(4, 64, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64).to(dtype)
        cat = torch.tensor([0, 1, 2, 3])
        out = net(x, cat)
        out.logits.square().sum().backward()
        with torch.no_grad():
            evaluated = net.eval()(x.detach(), cat).logits
        grads = [p.grad for p in net.parameters() if p.grad is not None]  # the seg model's auxiliary head has none
        return [t.detach().double() for t in [out.logits, evaluated, *grads, *net.buffers()]]

    ref, fused, unfused = step(False, torch.float64), step(True, torch.float32), step(False, torch.float32)
    assert len(ref) == len(fused) == len(unfused)
    floor = 1e-3 * max(float(r.abs().max()) for r in ref)
    for r, f, u in zip(ref, fused, unfused, strict=True):
        if float(r.abs().max()) < floor:
            # a bias before a BatchNorm: its gradient is 0 in exact arithmetic, so both float32 models give rounding
            # noise only, whose size depends on the BLAS kernel and thread count: bound it, do not rank it
            assert float((f - r).abs().max()) <= 1e-3 * floor and float((u - r).abs().max()) <= 1e-2 * floor
            continue
        scale = float(r.abs().max())
        err_f, err_u = float((f - r).abs().max()) / scale, float((u - r).abs().max()) / scale
        assert err_f <= max(err_u, 1e-4), (err_f, err_u)

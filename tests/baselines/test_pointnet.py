"""PointNet model, data and schedule: shapes, TF-faithful settings, hand examples."""

import numpy as np
import pytest
import torch
from torch import nn

from baselines.pointnet.config import TrainCfg
from baselines.pointnet.data import (
    ObjectCloudSource,
    PartSpace,
    PointNetDataset,
    normalize_unit_sphere,
    resample_indices,
    rotate_up,
)
from baselines.pointnet.evaluation import restricted_argmax
from baselines.pointnet.model import (
    PointNetCfg,
    PointNetCls,
    PointNetSeg,
    TNet,
    _PointLinear,
    build_model,
    feature_transform_regularizer,
    set_bn_momentum,
)
from baselines.pointnet.schedules import bn_momentum_at, lr_at
from tests.baselines import ToyDataset
from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True)(one_torch_thread)


class TestShapes:
    def test_cls(self, device):
        net = PointNetCls(5).to(device).eval()
        out = net(torch.rand(2, 32, 3, device=device))
        assert out.logits.shape == (2, 5) and out.cls_logits.shape == (2, 5)
        assert out.feature_transform.shape == (2, 64, 64)

    def test_seg(self, device):
        net = PointNetSeg(50, 16).to(device).eval()
        out = net(torch.rand(2, 32, 3, device=device), torch.tensor([0, 15], device=device))
        assert out.logits.shape == (2, 32, 50) and out.cls_logits.shape == (2, 16)
        assert out.feature_transform.shape == (2, 128, 128)

    def test_tf_widths(self):
        seg = PointNetSeg(50, 16)
        # 2048 global + 16 one-hot + 64 + 128 + 128 + 512 + 2048 local channels (TF part_seg, yanx27's 4944)
        assert seg.seg_head[0][0].weight.shape == (256, 4944)
        assert seg.seg_head[-1].weight.shape == (50, 128)
        cls = PointNetCls(40)
        lin = [m for m in cls.head.modules() if isinstance(m, nn.Linear)]
        assert [(m.in_features, m.out_features) for m in lin] == [(1024, 512), (512, 256), (256, 40)]
        widths = [layer[0].weight.shape[0] for layer in [*cls.encoder.before, *cls.encoder.after]]
        assert widths == [64, 64, 64, 128, 1024]

    def test_no_transforms(self):
        cfg = PointNetCfg(input_transform=False, feature_transform=False, width=0.125)
        out = PointNetCls(3, cfg).eval()(torch.rand(2, 16, 3))
        assert out.feature_transform is None


class TestTNet:
    def test_starts_at_identity(self):
        for k, cin in ((3, 3), (64, 64)):
            t = TNet(cin, k, PointNetCfg()).eval()
            eye = torch.eye(k).expand(4, k, k)
            torch.testing.assert_close(t(torch.randn(4, 20, cin)), eye, rtol=0, atol=0)
            assert torch.count_nonzero(t.out.weight) == 0

    def test_port_adds_identity(self):
        t = TNet(3, 3, PointNetCfg(variant="port")).eval()
        assert torch.count_nonzero(t.out.weight) > 0  # default init
        with torch.no_grad():
            t.out.weight.zero_()
            t.out.bias.zero_()
        torch.testing.assert_close(t(torch.randn(2, 10, 3)), torch.eye(3).expand(2, 3, 3))

    def test_transform_is_row_vector_matmul(self):
        # TF: tf.matmul(point_cloud [B, N, 3], transform [B, 3, 3]), i.e. x' = x · A for row vectors
        a = torch.tensor([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])

        class Fixed(nn.Module):
            def forward(self, x):
                return a.expand(x.shape[0], 3, 3)

        net = PointNetCls(2, PointNetCfg(width=0.125, feature_transform=False)).eval()
        x = torch.randn(1, 8, 3)
        net.encoder.input_tnet = Fixed()
        seen = []
        net.encoder.before[0].register_forward_hook(lambda m, inp, out: seen.append(inp[0]))
        net(x)
        torch.testing.assert_close(seen[0], x @ a)  # channels last: [B, N, 3]


class TestLayouts:
    """The fast channels-last model against its twin (``[B, C, N]`` features, the concatenated 4,944-channel
    segmentation input, as the TF graph): same parameters, outputs and gradients (float64, so that no max-pool
    winner flips on rounding)."""

    @staticmethod
    def _pair(task, **kw):
        nets = []
        for layout in ("channels_last", "channels_first"):
            torch.manual_seed(3)
            cfg = PointNetCfg(layout=layout, dropout_cls=0.0, dropout_seg=0.0, **kw)
            nets.append(build_model(task, cfg, 4, 9).double().train())
        return nets

    @pytest.mark.parametrize("task", ["cls", "seg"])
    @pytest.mark.parametrize("variant", ["faithful", "port"])
    def test_outputs_and_gradients_agree(self, task, variant):
        fast, twin = self._pair(task, variant=variant, width=0.25)
        sf, st = fast.state_dict(), twin.state_dict()
        assert sf.keys() == st.keys() and all(torch.equal(sf[k], st[k]) for k in sf)  # same init, same names
        g = torch.Generator().manual_seed(0)
        x = torch.rand(3, 50, 3, generator=g, dtype=torch.float64)
        cat = torch.tensor([0, 3, 1])
        outs = []
        for net in (fast, twin):
            out = net(x, cat)
            w = torch.linspace(-1, 1, out.logits.numel(), dtype=torch.float64).view_as(out.logits)
            loss = (w * out.logits).sum() + out.cls_logits.square().sum()
            loss = loss + feature_transform_regularizer(out.feature_transform, variant)
            loss.backward()
            outs.append(out)
        torch.testing.assert_close(outs[0].logits, outs[1].logits, rtol=1e-9, atol=1e-10)
        torch.testing.assert_close(outs[0].feature_transform, outs[1].feature_transform, rtol=1e-9, atol=1e-10)
        # biases before a BatchNorm have a gradient of 0 up to rounding: compare on the network's gradient scale
        scale = max(float(p.grad.abs().max()) for p in twin.parameters() if p.grad is not None)
        for (name, pf), (_, pt) in zip(fast.named_parameters(), twin.named_parameters(), strict=True):
            if pt.grad is None:
                assert pf.grad is None, name
                continue
            torch.testing.assert_close(pf.grad, pt.grad, rtol=1e-7, atol=1e-10 * scale, msg=name)

    def test_without_batch_norm_and_transforms(self):
        fast, twin = self._pair("seg", batch_norm=False, input_transform=False, feature_transform=False)
        x = torch.rand(2, 17, 3, dtype=torch.float64)
        cat = torch.tensor([2, 0])
        torch.testing.assert_close(fast(x, cat).logits, twin(x, cat).logits, rtol=1e-9, atol=1e-10)

    def test_loads_conv1d_checkpoints(self):
        # the model before the layouts held nn.Conv1d weights [Cout, Cin, 1]; they load into both layouts
        net = PointNetSeg(9, 4, PointNetCfg(width=0.125))
        conv = {f"{name}.weight" for name, m in net.named_modules() if isinstance(m, _PointLinear)}
        old = {k: v[:, :, None] if k in conv else v for k, v in net.state_dict().items()}
        assert len(conv) == 15  # 3 + 3 T-Net layers, 5 trunk layers, 4 segmentation-head layers
        assert sum(v.dim() == 3 for v in old.values()) == len(conv)
        other = PointNetSeg(9, 4, PointNetCfg(width=0.125, layout="channels_first"))
        other.load_state_dict(old)
        assert all(torch.equal(other.state_dict()[k], net.state_dict()[k]) for k in net.state_dict())


class TestRegularizer:
    def test_hand_example(self):
        # A = diag(2, 1): A Aᵀ - I = diag(3, 0), ||.||² = 9; identity contributes 0
        a = torch.stack([torch.diag(torch.tensor([2.0, 1.0])), torch.eye(2)])
        assert feature_transform_regularizer(a, "faithful").item() == pytest.approx(
            0.5 * 9
        )  # TF l2_loss: ½ Σ
        assert feature_transform_regularizer(a, "port").item() == pytest.approx(
            (3.0 + 0.0) / 2
        )  # mean ||.||_F

    def test_batch_sum(self):
        a = torch.diag(torch.tensor([2.0, 1.0]))[None].repeat(3, 1, 1)
        assert feature_transform_regularizer(a).item() == pytest.approx(3 * 4.5)


class TestFaithfulSettings:
    def test_dropout_and_bn(self):
        cls = PointNetCls(4)
        assert [m.p for m in cls.modules() if isinstance(m, nn.Dropout)] == [0.3, 0.3]  # keep 0.7
        seg = PointNetSeg(9, 4)
        assert [m.p for m in seg.seg_head if isinstance(m, nn.Dropout)] == [0.2, 0.2]  # keep 0.8
        assert [m.p for m in seg.cls_head if isinstance(m, nn.Dropout)] == [0.3]
        bns = [m for m in cls.modules() if isinstance(m, nn.BatchNorm1d)]
        assert bns and all(m.eps == 1e-3 for m in bns)
        set_bn_momentum(cls, 0.125)
        assert all(m.momentum == 0.125 for m in bns)
        assert PointNetCfg().reg_weight == 0.001

    def test_bn_momentum_schedule(self):
        cfg, spe = TrainCfg(), 192  # 6 steps of 32 per epoch
        got = [bn_momentum_at(cfg, "cls", e * spe, spe) for e in (0, 19, 20, 40, 60, 80, 100, 120, 140)]
        assert got == pytest.approx([0.5, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.01, 0.01])
        seg = [bn_momentum_at(cfg, "seg", e * spe, spe) for e in (0, 20, 40, 80)]  # TF: BN step doubled
        assert seg == pytest.approx([0.5, 0.5, 0.25, 0.125])

    def test_lr_schedule(self):
        cfg, spe = TrainCfg(), 192
        assert [lr_at(cfg, "cls", e * spe, spe) for e in (0, 20, 40)] == pytest.approx([1e-3, 7e-4, 4.9e-4])
        assert [lr_at(cfg, "seg", e * spe, spe) for e in (0, 20, 40)] == pytest.approx([1e-3, 5e-4, 2.5e-4])
        assert lr_at(cfg, "cls", 10_000 * spe, spe) == pytest.approx(1e-5)  # floor
        tf = TrainCfg(lr_decay_step_samples=200_000)  # TF's absolute step
        assert lr_at(tf, "cls", 199_999, spe) == 1e-3 and lr_at(tf, "cls", 200_000, spe) == pytest.approx(
            7e-4
        )
        assert bn_momentum_at(tf, "cls", 200_000, spe) == pytest.approx(0.25)


class TestData:
    def test_part_space(self):
        space = PartSpace.from_dataset(ToyDataset(per_category=1))
        assert space.categories == ("ball", "box") and space.num_parts == 5
        np.testing.assert_array_equal(space.to_global(1, np.array([0, 2, -1])), [2, 4, -1])
        np.testing.assert_array_equal(space.to_local(1, np.array([0, 2, 4])), [-1, 0, 2])
        assert space.category_parts(0) == [0, 1]
        m = space.mask()
        assert m.tolist() == [[True, True, False, False, False], [False, False, True, True, True]]

    def testrestricted_argmax(self):
        mask = PartSpace(("a", "b"), (("x",), ("y", "z"))).mask()
        logits = torch.tensor([[[9.0, 1.0, 2.0], [9.0, 3.0, 2.0]]])  # part 0 is best but not of category b
        assert restricted_argmax(logits, torch.tensor([1]), mask).tolist() == [[2, 1]]

    def test_normalize_and_rotate(self):
        p = np.random.default_rng(0).standard_normal((50, 3)) * 3 + 5
        q = normalize_unit_sphere(p)
        assert np.allclose(q.mean(0), 0, atol=1e-6) and np.isclose(np.linalg.norm(q, axis=1).max(), 1)
        r = rotate_up(q, 0.7)
        np.testing.assert_allclose(r[:, 2], q[:, 2], atol=1e-6)  # z-up: z unchanged
        np.testing.assert_allclose(np.linalg.norm(r, axis=1), np.linalg.norm(q, axis=1), atol=1e-6)

    def test_resample(self):
        rng = np.random.default_rng(0)
        assert len(set(resample_indices(10, 10, rng))) == 10
        idx = resample_indices(5, 12, rng)
        assert len(idx) == 12 and set(idx) == set(range(5))

    def test_items_seeded_and_augmented(self):
        src = ObjectCloudSource(ToyDataset(per_category=2))
        ds = PointNetDataset(src, [0, 3], num_points=64, seed=1, augment=True)
        a, b = ds[1], ds[1]
        torch.testing.assert_close(a["points"], b["points"])
        assert a["points"].shape == (64, 3) and a["labels"].shape == (64,) and int(a["category"]) == 1
        assert set(a["labels"].tolist()) <= {2, 3, 4}  # global ids of "box"
        ds.set_epoch(1)
        assert not torch.equal(ds[1]["points"], a["points"])
        plain = PointNetDataset(src, [0], num_points=64, seed=1)[0]["points"]
        assert plain.norm(dim=1).max() <= 1 + 1e-5

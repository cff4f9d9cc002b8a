"""PointNet classification and part segmentation (Qi et al., CVPR 2017) as plain ``nn.Module`` s.

``variant="faithful"`` follows the original TF release (charlesq34/pointnet ``models/pointnet_cls.py``,
``models/transform_nets.py``, ``part_seg/pointnet_part_seg.py``):

- T-Nets: shared MLP 64-128-1024 (+BN+ReLU), max-pool, FC 512-256 (+BN+ReLU), a final linear layer with **zero
  weights and identity bias** (the transform starts exactly at the identity);
- classification trunk 64-64-(feature T-Net, K=64)-64-128-1024, head FC 512-dropout-256-dropout-C with dropout
  keep 0.7 (``p = 0.3``);
- part segmentation trunk 64-128-128-(feature T-Net, K=128)-512-2048, global feature + one-hot category tiled
  and concatenated with all local features (64+128+128+512+2048 → 4944 input channels with 16 categories),
  head 256-dropout(keep 0.8)-256-dropout(keep 0.8)-128-parts; auxiliary classification head 256-256-dropout
  (keep 0.7)-C;
- BN epsilon 1e-3 (``tf_util.batch_norm_template``); BN momentum is set by the trainer
  (:func:`set_bn_momentum`) from the TF schedule;
- regulariser ``0.001 · ½ · Σ_batch ‖A·Aᵀ − I‖²`` (``tf.nn.l2_loss``) on the feature transform only.

``variant="port"`` reproduces the popular PyTorch port (fxia22/pointnet.pytorch): T-Net default init with the
identity added to the output, PyTorch BN epsilon, regulariser ``0.001 · mean_batch ‖A·Aᵀ − I‖_F`` (not
squared). Widths and the heads are the same in both variants so that checkpoints are comparable.

Point layout: inputs are ``[B, N, 3]`` (batch first, as the data layer). ``layout="channels_last"`` (default)
runs the shared per-point MLPs as matrix products on ``[B, N, C]`` (BatchNorm over the flattened ``[B·N, C]``)
and splits the segmentation head's first layer: the global feature and one-hot are the same for every point of
a cloud, so their part of the 4,944-channel product is computed once per cloud and broadcast, and the
per-point features are multiplied piece by piece instead of being concatenated. ``layout="channels_first"`` is
its slow, obvious twin: ``Conv1d``-style ``[B, C, N]`` features and the concatenated 4,944-channel input, as
the TF graph. Both have the same parameters (a checkpoint of one loads into the other) and the same outputs and
gradients up to float rounding (tested). The transform multiplies row vectors, ``x' = x · A`` (as TF's
``tf.matmul(point_cloud, transform)``).
"""

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from baselines.pointnet.fused import bn_relu_pool, fusable

__all__ = [
    "PointNetCfg",
    "PointNetOutput",
    "TNet",
    "PointNetCls",
    "PointNetSeg",
    "feature_transform_regularizer",
    "set_bn_momentum",
    "build_model",
]


@dataclass
class PointNetCfg:
    """PointNet architecture settings.

    Attributes:
        variant: ``"faithful"`` (TF release) or ``"port"`` (fxia22-style init and regulariser).
        input_transform: use the 3×3 input T-Net.
        feature_transform: use the feature T-Net (and its regulariser).
        reg_weight: weight of the feature-transform regulariser (TF 0.001).
        dropout_cls: dropout probability of the classification heads (TF keep 0.7 → 0.3).
        dropout_seg: dropout probability of the segmentation head (TF keep 0.8 → 0.2).
        batch_norm: BatchNorm after every hidden layer (TF: yes; ``False`` only for tests and DDP checks).
        width: channel multiplier (1.0 = TF widths; smaller only for tests and benchmarks of the plumbing).
        one_hot: feed the one-hot object category to the segmentation head (TF: yes).
        layout: ``"channels_last"`` (fast: matrix products on ``[B, N, C]``, split segmentation input) or
            ``"channels_first"`` (its twin: ``[B, C, N]`` as the TF graph). Changes speed, not results.
        fused: channels last on the CPU, run each shared layer's BatchNorm + ReLU (+ max over the points) as
            one numba kernel (:mod:`baselines.pointnet.fused`). Changes speed, not results.
    """

    variant: Literal["faithful", "port"] = "faithful"
    input_transform: bool = True
    feature_transform: bool = True
    reg_weight: float = 0.001
    dropout_cls: float = 0.3
    dropout_seg: float = 0.2
    batch_norm: bool = True
    width: float = 1.0
    one_hot: bool = True
    layout: Literal["channels_last", "channels_first"] = "channels_last"
    fused: bool = True


class PointNetOutput(NamedTuple):
    """Outputs of a PointNet forward pass.

    Attributes:
        logits: ``[B, C]`` class logits (classifier) or ``[B, N, P]`` part logits (segmenter).
        cls_logits: ``[B, C]`` class logits of the auxiliary head (segmenter), else the same as ``logits``.
        feature_transform: ``[B, K, K]`` feature transform, or ``None``.
    """

    logits: Tensor
    cls_logits: Tensor
    feature_transform: Tensor | None


def _w(c: int, width: float) -> int:
    return max(4, int(round(c * width)))


def _bn(c: int, cfg: PointNetCfg) -> nn.Module:
    """BatchNorm over channels of ``[B, C]`` or ``[B, C, N]`` (TF epsilon 1e-3 when faithful)."""
    if not cfg.batch_norm:
        return nn.Identity()
    if cfg.variant == "faithful":
        return nn.BatchNorm1d(c, eps=1e-3, momentum=0.5)  # momentum then follows the TF schedule
    return nn.BatchNorm1d(c)


class _PointLinear(nn.Module):
    """Per-point linear map with weight ``[Cout, Cin]`` (a kernel-size-1 convolution).

    ``channels_last``: ``[B, N, Cin] -> [B, N, Cout]`` as one matrix product; else ``[B, Cin, N] ->
    [B, Cout, N]`` by ``conv1d``. Initialised as ``nn.Conv1d(cin, cout, 1)`` (same values from the same seed).
    """

    def __init__(self, cin: int, cout: int, channels_last: bool):
        super().__init__()
        self.channels_last = channels_last
        self.weight = nn.Parameter(torch.empty(cout, cin))
        self.bias = nn.Parameter(torch.empty(cout))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))  # nn.Conv1d / nn.Linear default
        bound = 1.0 / math.sqrt(cin)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        if self.channels_last:
            return F.linear(x, self.weight, self.bias)
        return F.conv1d(x, self.weight[:, :, None], self.bias)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        w = state_dict.get(prefix + "weight")
        if w is not None and w.dim() == 3:  # checkpoints of the nn.Conv1d model: [Cout, Cin, 1]
            state_dict[prefix + "weight"] = w[:, :, 0]
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


def _bn_relu(bn: nn.Module, relu: nn.Module, y: Tensor, channels_last: bool) -> Tensor:
    """BatchNorm + ReLU over the channels of per-point features (statistics over batch and points in both
    layouts). Channels last, BN runs on the flattened ``[B·N, C]`` and the in-place ReLU on BN's own output
    (not on a view of it, which would make autograd copy slices back)."""
    if channels_last:
        return relu(bn(y.reshape(-1, y.shape[-1]))).view(y.shape)
    return relu(bn(y))


class _ConvBNReLU(nn.Sequential):
    """Shared per-point layer: ``[B, N, Cin] -> [B, N, Cout]`` (channels last) or ``[B, Cin, N] ->
    [B, Cout, N]``."""

    def __init__(self, cin: int, cout: int, cfg: PointNetCfg):
        cl = cfg.layout == "channels_last"
        super().__init__(_PointLinear(cin, cout, cl), _bn(cout, cfg), nn.ReLU(inplace=True))
        self.channels_last = cl
        self.fused = cl and cfg.fused

    def forward(self, x: Tensor) -> Tensor:
        return self.forward_pool(x, dense=True, pool=False)[0]

    def forward_pool(self, x: Tensor, dense: bool, pool: bool) -> tuple[Tensor | None, Tensor | None]:
        """The layer's output (if ``dense``) and its max over the points ``[B, Cout]`` (if ``pool``)."""
        lin, bn = self[0], self[1]
        if self.fused and fusable(x, bn):
            b, n, cin = x.shape
            y = torch.mm(x.reshape(b * n, cin), lin.weight.t())  # the bias is folded into the BatchNorm
            out, pooled = bn_relu_pool(y, lin.bias, bn, n, dense, pool)
            return (out.view(b, n, -1) if dense else None), pooled
        out = _bn_relu(bn, self[2], lin(x), self.channels_last)
        return out, (_max_pool(out, 1 if self.channels_last else 2) if pool else None)

    def forward_split(self, per_cloud: Tensor, per_point: list[Tensor]) -> Tensor:
        """The layer on ``cat([per_cloud broadcast over points, *per_point], channels)`` without building it.

        Args:
            per_cloud: ``[B, Cg]`` features shared by every point of a cloud (first ``Cg`` input channels).
            per_point: ``[B, N, C_i]`` features (channels last), in input-channel order.

        Returns:
            ``[B, N, Cout]``, equal to ``self(cat(...))`` up to float rounding.
        """
        lin = self[0]
        widths = [per_cloud.shape[1]] + [f.shape[-1] for f in per_point]
        w = lin.weight.split(widths, dim=1)
        y = F.linear(per_point[0], w[1])
        for f, wi in zip(per_point[1:], w[2:], strict=True):
            y = y + F.linear(f, wi)
        y = y + F.linear(per_cloud, w[0], lin.bias)[:, None, :]
        if self.fused and fusable(y, self[1]):
            b, n, c = y.shape
            return bn_relu_pool(y.reshape(b * n, c), None, self[1], n)[0].view(b, n, c)
        return _bn_relu(self[1], self[2], y, True)


class _FCBNReLU(nn.Sequential):
    """Fully connected layer: ``[B, Cin] -> [B, Cout]``."""

    def __init__(self, cin: int, cout: int, cfg: PointNetCfg):
        super().__init__(nn.Linear(cin, cout), _bn(cout, cfg), nn.ReLU(inplace=True))


class TNet(nn.Module):
    """Transformation network predicting a ``K×K`` matrix from per-point features (``[B, N, Cin]`` channels
    last, else ``[B, Cin, N]``).

    Args:
        cin: input channels (3 for the input transform).
        k: output size ``K``.
        cfg: architecture settings (``faithful``: zero-init last layer, bias = identity).
    """

    def __init__(self, cin: int, k: int, cfg: PointNetCfg):
        super().__init__()
        w = cfg.width
        self.k = k
        self.faithful = cfg.variant == "faithful"
        self.point_dim = 1 if cfg.layout == "channels_last" else 2
        self.mlp = nn.Sequential(
            _ConvBNReLU(cin, _w(64, w), cfg),
            _ConvBNReLU(_w(64, w), _w(128, w), cfg),
            _ConvBNReLU(_w(128, w), _w(1024, w), cfg),
        )
        self.fc = nn.Sequential(
            _FCBNReLU(_w(1024, w), _w(512, w), cfg), _FCBNReLU(_w(512, w), _w(256, w), cfg)
        )
        self.out = nn.Linear(_w(256, w), k * k)
        self.register_buffer("eye", torch.eye(k).flatten(), persistent=False)
        if self.faithful:
            nn.init.zeros_(self.out.weight)
            with torch.no_grad():
                self.out.bias.copy_(torch.eye(k).flatten())

    def forward(self, x: Tensor) -> Tensor:
        """Per-point features -> transform ``[B, K, K]``."""
        g = self.mlp[-1].forward_pool(self.mlp[:-1](x), dense=False, pool=True)[1]  # [B, 1024]
        t = self.out(self.fc(g))  # [B, K*K]
        if not self.faithful:
            t = t + self.eye.to(t.dtype)
        return t.view(-1, self.k, self.k)


def _apply(x: Tensor, transform: Tensor, channels_last: bool) -> Tensor:
    """Row-vector transform of per-point features by ``[B, C, C]``: ``x A`` (``[B, N, C]``) or ``(xᵀ A)ᵀ``
    (``[B, C, N]``)."""
    if channels_last:
        return torch.bmm(x, transform.to(x.dtype))
    return torch.bmm(x.transpose(1, 2), transform.to(x.dtype)).transpose(1, 2)


class _PointMax(torch.autograd.Function):
    """Max over the points of channels-last features ``[B, N, C] -> [B, C]``: ``amax`` forward (a vectorised
    reduction, ~5x faster than ``max`` with indices here) and the gradient sent to the points equal to the maximum.

    Equal to ``max(dim=1).values`` and its gradient: the inputs are ReLU outputs, so ties are exact zeros (whose
    gradient the ReLU then drops) or have probability zero.
    """

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        v = x.amax(dim=1)
        ctx.save_for_backward(x, v)
        return v

    @staticmethod
    def backward(ctx, g: Tensor) -> Tensor:
        x, v = ctx.saved_tensors
        return torch.where(x == v[:, None, :], g[:, None, :], 0.0)


def _max_pool(x: Tensor, dim: int) -> Tensor:
    """Symmetric max over the points (TF ``max_pool2d`` over ``[N, 1]``: the gradient goes to the maximum).
    ``dim=1``: channels last (:class:`_PointMax`); ``dim=2``: the twin's ``max`` with indices."""
    if dim == 1:
        return _PointMax.apply(x)
    return x.max(dim=dim).values


def feature_transform_regularizer(transform: Tensor, variant: str = "faithful") -> Tensor:
    """Orthogonality penalty of a batch of transforms (unweighted).

    Args:
        transform: ``[B, K, K]``.
        variant: ``"faithful"``: ``½ Σ_batch ‖A Aᵀ − I‖²_F`` (TF ``tf.nn.l2_loss``: a batch *sum*);
            ``"port"``: ``mean_batch ‖A Aᵀ − I‖_F`` (fxia22).

    Returns:
        scalar tensor (float32 even under autocast).
    """
    a = transform.float()
    d = torch.bmm(a, a.transpose(1, 2)) - torch.eye(a.shape[1], device=a.device, dtype=a.dtype)
    if variant == "faithful":
        return 0.5 * d.square().sum()
    return torch.linalg.matrix_norm(d).mean()


class _Encoder(nn.Module):
    """Shared trunk: optional input T-Net, per-point layers with an optional feature T-Net, max-pool.

    Args:
        before: widths before the feature transform (cls ``[64, 64]``, seg ``[64, 128, 128]``).
        after: widths after it (cls ``[64, 128, 1024]``, seg ``[512, 2048]``).
    """

    def __init__(self, before: list[int], after: list[int], cfg: PointNetCfg):
        super().__init__()
        w = cfg.width
        self.input_tnet = TNet(3, 3, cfg) if cfg.input_transform else None
        b = [_w(c, w) for c in before]
        a = [_w(c, w) for c in after]
        self.before = nn.ModuleList(_ConvBNReLU(ci, co, cfg) for ci, co in zip([3] + b[:-1], b, strict=True))
        self.feature_tnet = TNet(b[-1], b[-1], cfg) if cfg.feature_transform else None
        self.after = nn.ModuleList(
            _ConvBNReLU(ci, co, cfg) for ci, co in zip([b[-1]] + a[:-1], a, strict=True)
        )
        self.local_channels = sum(b) + sum(a)
        self.global_channels = a[-1]
        self.channels_last = cfg.layout == "channels_last"

    def forward(self, points: Tensor, local: bool = True) -> tuple[Tensor, list[Tensor], Tensor | None]:
        """``[B, N, 3]`` -> (global ``[B, G]``, local features (pre-transform; ``[B, N, C_i]`` channels last, else
        ``[B, C_i, N]``; with ``local=False`` the last layer's are not returned), transform)."""
        cl = self.channels_last
        x = points if cl else points.transpose(1, 2)
        if self.input_tnet is not None:
            x = _apply(x, self.input_tnet(x), cl)
        feats = []
        for layer in self.before:
            x = layer(x)
            feats.append(x)
        ft = None
        if self.feature_tnet is not None:
            ft = self.feature_tnet(x)
            x = _apply(x, ft, cl)
        for layer in self.after[:-1]:
            x = layer(x)
            feats.append(x)
        x, g = self.after[-1].forward_pool(x, dense=local, pool=True)
        if local:
            feats.append(x)
        return g, feats, ft


class PointNetCls(nn.Module):
    """PointNet classifier: ``[B, N, 3]`` -> ``[B, C]`` logits.

    Args:
        num_classes: ``C``.
        cfg: architecture settings.
        trunk: ``"cls"`` (TF classifier) or ``"seg"``: the part-segmentation trunk with its auxiliary
            classification head (TF ``cla/`` branch: 256-256-dropout-C), used to pre-train a segmenter's
            encoder on a classification-only source such as ModelNet40.

    Example:
        >>> net = PointNetCls(4, PointNetCfg(width=0.125)).eval()
        >>> net(torch.rand(2, 64, 3)).logits.shape
        torch.Size([2, 4])
    """

    def __init__(self, num_classes: int, cfg: PointNetCfg | None = None, trunk: str = "cls"):
        super().__init__()
        cfg = cfg or PointNetCfg()
        self.cfg = cfg
        w = cfg.width
        if trunk == "cls":
            self.encoder = _Encoder([64, 64], [64, 128, 1024], cfg)
            self.head = nn.Sequential(
                _FCBNReLU(self.encoder.global_channels, _w(512, w), cfg),
                nn.Dropout(cfg.dropout_cls),
                _FCBNReLU(_w(512, w), _w(256, w), cfg),
                nn.Dropout(cfg.dropout_cls),
                nn.Linear(_w(256, w), num_classes),
            )
        elif trunk == "seg":
            self.encoder = _Encoder([64, 128, 128], [512, 2048], cfg)
            self.head = nn.Sequential(
                _FCBNReLU(self.encoder.global_channels, _w(256, w), cfg),
                _FCBNReLU(_w(256, w), _w(256, w), cfg),
                nn.Dropout(cfg.dropout_cls),
                nn.Linear(_w(256, w), num_classes),
            )
        else:
            raise ValueError(f"trunk must be 'cls' or 'seg', got {trunk!r}")

    def forward(self, points: Tensor, category: Tensor | None = None) -> PointNetOutput:
        """Args: points ``[B, N, 3]``; category is ignored (same signature as :class:`PointNetSeg`)."""
        g, _, ft = self.encoder(points, local=False)
        logits = self.head(g)
        return PointNetOutput(logits, logits, ft)


class PointNetSeg(nn.Module):
    """PointNet part segmenter: points ``[B, N, 3]`` + category ``[B]`` -> part logits ``[B, N, P]``.

    Args:
        num_parts: ``P``, the union of all (category, part) pairs (global part ids).
        num_categories: ``C`` (one-hot width and auxiliary classifier size).
        cfg: architecture settings.

    Example:
        >>> net = PointNetSeg(9, 4, PointNetCfg(width=0.125)).eval()
        >>> out = net(torch.rand(2, 64, 3), torch.tensor([0, 3]))
        >>> out.logits.shape, out.cls_logits.shape
        (torch.Size([2, 64, 9]), torch.Size([2, 4]))
    """

    def __init__(self, num_parts: int, num_categories: int, cfg: PointNetCfg | None = None):
        super().__init__()
        cfg = cfg or PointNetCfg()
        self.cfg = cfg
        self.num_categories = num_categories
        w = cfg.width
        self.encoder = _Encoder([64, 128, 128], [512, 2048], cfg)
        g = self.encoder.global_channels
        self.cls_head = nn.Sequential(
            _FCBNReLU(g, _w(256, w), cfg),
            _FCBNReLU(_w(256, w), _w(256, w), cfg),
            nn.Dropout(cfg.dropout_cls),
            nn.Linear(_w(256, w), num_categories),
        )
        cin = g + (num_categories if cfg.one_hot else 0) + self.encoder.local_channels
        self.seg_head = nn.Sequential(
            _ConvBNReLU(cin, _w(256, w), cfg),
            nn.Dropout(cfg.dropout_seg),
            _ConvBNReLU(_w(256, w), _w(256, w), cfg),
            nn.Dropout(cfg.dropout_seg),
            _ConvBNReLU(_w(256, w), _w(128, w), cfg),
            _PointLinear(_w(128, w), num_parts, cfg.layout == "channels_last"),
        )

    def forward(self, points: Tensor, category: Tensor) -> PointNetOutput:
        """Args: points ``[B, N, 3]``; category ``[B]`` int64 object category ids."""
        n = points.shape[1]
        glob, feats, ft = self.encoder(points)  # [B, G], list of [B, C_i, N]
        cls_logits = self.cls_head(glob)
        top = [glob]
        if self.cfg.one_hot:
            top.append(F.one_hot(category, self.num_categories).to(glob.dtype))
        top = torch.cat(top, dim=1)  # [B, G(+C)]: the same for every point of a cloud
        first, rest = self.seg_head[0], self.seg_head[1:]
        if self.cfg.layout == "channels_last":
            return PointNetOutput(rest(first.forward_split(top, feats)), cls_logits, ft)  # [B, N, P]
        x = torch.cat([top[:, :, None].expand(-1, -1, n), *feats], dim=1)  # [B, 4944, N]
        return PointNetOutput(rest(first(x)).transpose(1, 2), cls_logits, ft)


def build_model(
    task: str, cfg: PointNetCfg, num_categories: int, num_parts: int, trunk: str = "cls"
) -> nn.Module:
    """``task="cls"`` -> :class:`PointNetCls` (with ``trunk``); ``"seg"`` -> :class:`PointNetSeg`."""
    if task == "cls":
        return PointNetCls(num_categories, cfg, trunk)
    if task == "seg":
        return PointNetSeg(num_parts, num_categories, cfg)
    raise ValueError(f"task must be 'cls' or 'seg', got {task!r}")


def set_bn_momentum(model: nn.Module, momentum: float) -> None:
    """Set the (PyTorch-convention) momentum of every BatchNorm layer (TF ``bn_decay = 1 - momentum``)."""
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.momentum = momentum


def staircase(
    initial: float, rate: float, step: float, t: float, floor: float = 0.0, ceiling: float = math.inf
) -> float:
    """``clip(initial · rate^floor(t / step), floor, ceiling)`` (TF ``exponential_decay(staircase=True)``)."""
    return float(min(ceiling, max(floor, initial * rate ** math.floor(t / step))))

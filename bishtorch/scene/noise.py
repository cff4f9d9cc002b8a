"""Structured-light depth noise (reference_notes.md F.2; Kinect-v1-class, applied to Orbbec-like frames).

Steps, in order (each can be switched off):

1. lateral noise: each pixel takes the values of the pixel at a Gaussian offset, ``sigma_L [px] =
   lateral_a + lateral_b * theta / (pi/2 - theta)`` (nearest-pixel resampling, so edges stay sharp and
   the labels move with the depth);
2. axial noise: ``z += N(0, sigma_z)``, ``sigma_z = axial_a + axial_b (z - axial_z0)^2``, plus
   ``axial_c / sqrt(z) * theta^2 / (pi/2 - theta)^2`` where ``theta > axial_angle_from_deg`` (Nguyen et al.
   2012; the wording of the angle term is unverified);
3. disparity quantisation: ``d = fx b / z`` rounded to ``disparity_step`` px (1/8 px: ``dz ~ z^2 / (8 fx b)``,
   ~2.9 mm at 1 m with ``fx b = 570.3 * 0.075``; Khoshelham 2012);
4. dropouts: at grazing angles (``theta > grazing_deg``), at depth discontinuities (probability
   ``edge_dropout``), and at random (``random_dropout``);
5. the camera's range cut.

``theta`` is the incidence angle between the surface normal and the viewing ray. Dropped pixels get
depth 0, object id -1, part label -1 and a zero normal.
"""

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from bishtorch.sensor.camera import CameraCfg, pixel_rays
from bishtorch.sensor.frames import NO_RETURN, Frame


@dataclass(frozen=True)
class NoiseCfg:
    """Depth-noise parameters (metres, pixels, degrees).

    Attributes:
        enabled: master switch; ``False`` returns the frame unchanged.
        lateral: resample with Gaussian pixel offsets.
        lateral_a, lateral_b: ``sigma_L`` coefficients [px].
        axial: add axial Gaussian noise.
        axial_a, axial_b, axial_z0: ``sigma_z`` coefficients [m, 1/m, m].
        axial_c: angle-term coefficient [m^1.5].
        axial_angle_from_deg: the angle term applies above this incidence angle.
        quantize: quantise the disparity.
        disparity_step: disparity step [px].
        grazing_deg: drop pixels with incidence angle above this (``>= 90`` disables).
        edge_threshold, edge_rel: a neighbour differing by more than ``edge_threshold + edge_rel * z`` marks
            a depth discontinuity.
        edge_radius: neighbourhood half-size [px] (1 = 3 x 3).
        edge_holes: pixels next to a no-return pixel count as discontinuities.
        edge_dropout: drop probability of a discontinuity pixel.
        random_dropout: drop probability of any pixel.
    """

    enabled: bool = True
    lateral: bool = True
    lateral_a: float = 0.8
    lateral_b: float = 0.035
    axial: bool = True
    axial_a: float = 0.0012
    axial_b: float = 0.0019
    axial_z0: float = 0.4
    axial_c: float = 0.0001
    axial_angle_from_deg: float = 60.0
    quantize: bool = True
    disparity_step: float = 0.125
    grazing_deg: float = 78.0
    edge_threshold: float = 0.02
    edge_rel: float = 0.0
    edge_radius: int = 1
    edge_holes: bool = True
    edge_dropout: float = 0.7
    random_dropout: float = 0.0


def incidence_angle(frame: Frame, cam: CameraCfg) -> Tensor:
    """``[*, H, W]`` angle [rad] between the surface normal and the viewing ray (0 where no return)."""
    rays = F.normalize(pixel_rays(cam, frame.normal.dtype, frame.normal.device), dim=-1)
    cos = (frame.normal * rays).sum(-1).abs().clamp(max=1.0)
    return torch.where(frame.valid(), torch.acos(cos), torch.zeros_like(cos))


def axial_sigma(z: Tensor, theta: Tensor, cfg: NoiseCfg) -> Tensor:
    """Axial noise standard deviation [m] for depth ``z`` [m] and incidence angle ``theta`` [rad]."""
    th = theta.clamp(max=math.pi / 2 - 1e-3)
    sigma = cfg.axial_a + cfg.axial_b * (z - cfg.axial_z0) ** 2
    extra = cfg.axial_c / z.clamp_min(1e-6).sqrt() * th ** 2 / (math.pi / 2 - th) ** 2
    return sigma + torch.where(theta > math.radians(cfg.axial_angle_from_deg), extra, torch.zeros_like(extra))


def lateral_sigma_px(theta: Tensor, cfg: NoiseCfg) -> Tensor:
    """Lateral noise standard deviation [px] for incidence angle ``theta`` [rad]."""
    th = theta.clamp(max=math.pi / 2 - 1e-3)
    return cfg.lateral_a + cfg.lateral_b * th / (math.pi / 2 - th)


def quantize_depth(z: Tensor, fx: float, baseline: float, step: float) -> Tensor:
    """Round the disparity ``fx * baseline / z`` to multiples of ``step`` px; ``z = 0`` stays 0."""
    fb = fx * baseline
    d = torch.round(fb / z.clamp_min(1e-9) / step) * step
    return torch.where((z > 0) & (d > 0), fb / d.clamp_min(1e-12), torch.zeros_like(z))


def depth_edge_mask(depth: Tensor, threshold: float, rel: float = 0.0, radius: int = 1,
                    holes: bool = True) -> Tensor:
    """Valid pixels next to a depth discontinuity.

    A valid pixel ``p`` is marked when a neighbour ``q`` inside the image with ``|u_q - u_p|, |v_q - v_p|
    <= radius`` is valid and ``|z_q - z_p| > threshold + rel * z_p``, or (``holes``) ``q`` has no return.

    Args:
        depth: ``[*, H, W]`` depth (``0`` = no return).
        threshold, rel: absolute [m] and relative jump thresholds.
        radius: neighbourhood half-size [px].
        holes: count no-return neighbours.

    Returns:
        ``[*, H, W]`` bool.
    """
    H, W = depth.shape[-2:]
    lead = depth.shape[:-2]
    z = depth.reshape(-1, 1, H, W)
    valid = z > 0
    # Pad with NaN: outside-image neighbours never count.
    zp = F.pad(z, (radius,) * 4, value=float("nan"))
    lim = threshold + rel * z
    edge = torch.zeros_like(valid)
    for dv in range(2 * radius + 1):
        for du in range(2 * radius + 1):
            q = zp[..., dv:dv + H, du:du + W]
            jump = (q > 0) & ((q - z).abs() > lim)
            if holes:
                jump |= q == 0
            edge |= jump
    return (edge & valid).reshape(*lead, H, W)


def _resample(frame: Frame, theta: Tensor, cfg: NoiseCfg, gen: torch.Generator) -> tuple[Frame, Tensor]:
    """Nearest-pixel resampling at Gaussian offsets (lateral noise)."""
    H, W = frame.depth.shape[-2:]
    dev = frame.depth.device
    sig = lateral_sigma_px(theta, cfg)
    du = torch.randn(theta.shape, generator=gen, device=dev, dtype=theta.dtype) * sig
    dv = torch.randn(theta.shape, generator=gen, device=dev, dtype=theta.dtype) * sig
    u = (torch.arange(W, device=dev) + du).round().long().clamp(0, W - 1)
    v = (torch.arange(H, device=dev)[:, None] + dv).round().long().clamp(0, H - 1)
    idx = (v * W + u).flatten(-2)  # [*, H*W]

    def take(x: Tensor) -> Tensor:
        if x.dim() == idx.dim() + 2:  # [*, H, W, 3]
            flat = x.flatten(-3, -2)
            return flat.gather(-2, idx.unsqueeze(-1).expand(*idx.shape, x.shape[-1])).reshape(x.shape)
        return x.flatten(-2).gather(-1, idx).reshape(x.shape)

    out = frame.with_(depth=take(frame.depth), object_id=take(frame.object_id),
                      part_label=take(frame.part_label), normal=take(frame.normal))
    return out, take(theta)


def apply_noise(frame: Frame, cam: CameraCfg, cfg: NoiseCfg = NoiseCfg(), seed: int = 0) -> Frame:
    """Apply the noise model to a frame (or a batch ``[P, H, W]``).

    Args:
        frame: noise-free frame from :func:`~bishtorch.scene.depth.render_depth`.
        cam: its camera (``fx``, ``baseline``, range).
        cfg: noise settings.
        seed: random seed (same seed, same frame -> same output).

    Returns:
        A new frame on the input's device; labels of dropped pixels are ``-1``.
    """
    if not cfg.enabled:
        return frame.with_()
    gen = torch.Generator(device=frame.depth.device).manual_seed(seed)
    theta = incidence_angle(frame, cam)
    if cfg.lateral:
        frame, theta = _resample(frame, theta, cfg, gen)
    z0 = frame.depth
    valid = z0 > 0
    z = z0
    if cfg.axial:
        noise = torch.randn(z.shape, generator=gen, device=z.device, dtype=z.dtype)
        z = torch.where(valid, z + noise * axial_sigma(z0.clamp_min(1e-6), theta, cfg), z)
    if cfg.quantize:
        z = quantize_depth(torch.where(valid, z.clamp_min(1e-3), z), cam.fx, cam.baseline, cfg.disparity_step)
    drop = ~valid
    if cfg.grazing_deg < 90:
        drop |= theta > math.radians(cfg.grazing_deg)
    if cfg.edge_dropout > 0:
        edge = depth_edge_mask(z0, cfg.edge_threshold, cfg.edge_rel, cfg.edge_radius, cfg.edge_holes)
        drop |= edge & (torch.rand(z.shape, generator=gen, device=z.device) < cfg.edge_dropout)
    if cfg.random_dropout > 0:
        drop |= torch.rand(z.shape, generator=gen, device=z.device) < cfg.random_dropout
    drop |= (z < cam.min_range) | (z > cam.max_range)
    none = torch.full_like(frame.object_id, NO_RETURN)
    return frame.with_(depth=torch.where(drop, torch.zeros_like(z), z),
                       object_id=torch.where(drop, none, frame.object_id),
                       part_label=torch.where(drop, none, frame.part_label),
                       normal=torch.where(drop.unsqueeze(-1), torch.zeros_like(frame.normal), frame.normal))

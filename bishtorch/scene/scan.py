"""Simulated scans: ray-cast depth frames at every pose of a scan path, the depth noise, capture times.

:func:`simulate_scan` ray-casts depth / object-id / part-label frames at every pose of a
:class:`~bishtorch.scene.scan_path.ScanPath` (:func:`~bishtorch.scene.depth.render_depth`), then applies the depth
noise (:func:`~bishtorch.scene.noise.apply_noise`, one call on the whole batch: much faster than frame by frame on
a busy CPU), with simulated capture times. The noise of a frame depends on the whole path; a partial scan that
must share its frames with the full one is :meth:`~bishtorch.sensor.frames.Scan.prefix` of it (the noise-free
frames of :func:`~bishtorch.scene.scan_path.partial_path` are a prefix anyway).

Capture times model a stop-and-go scan: the arm moves joint-interpolated between poses at ``joint_speed``
(the slowest joint sets the duration) and waits ``dwell_s`` at each pose before the frame is taken
(``t_0 = dwell_s``).
"""

import torch
from torch import Tensor

from bishtorch.scene.depth import render_depth
from bishtorch.scene.noise import NoiseCfg, apply_noise
from bishtorch.scene.scan_path import ScanPath
from bishtorch.scene.tabletop import Scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Scan, SceneError

__all__ = ["capture_times", "simulate_scan"]


def capture_times(q: Tensor, joint_speed: float = 0.5, dwell_s: float = 0.5) -> Tensor:
    """Stop-and-go capture times ``[F]`` float64 [s] of joint states ``q [F, 6]`` (module docstring)."""
    if q.dim() != 2 or q.shape[0] == 0:
        raise SceneError(f"joint states must be [F, 6] with F >= 1, got {tuple(q.shape)}")
    qd = q.detach().double().cpu()
    move = (qd[1:] - qd[:-1]).abs().amax(-1) / joint_speed                      # [F - 1]
    steps = torch.cat([qd.new_zeros(1), move]) + dwell_s
    return steps.cumsum(0)


def _check_path(path: ScanPath) -> Tensor:
    """The path's poses ``[P, 4, 4]`` float64, validated."""
    T = torch.as_tensor(path.camera_poses)
    if T.dim() != 3 or tuple(T.shape[-2:]) != (4, 4) or T.shape[0] == 0:
        raise SceneError(f"scan path has no usable poses: camera_poses {tuple(T.shape)} (need [P, 4, 4], P >= 1)")
    if path.q.shape[0] != T.shape[0]:
        raise SceneError(f"scan path: {path.q.shape[0]} joint states for {T.shape[0]} poses")
    if not bool(torch.isfinite(T).all()):
        raise SceneError("scan path: non-finite camera poses")
    return T.double().cpu()


def simulate_scan(scene: Scene, path: ScanPath, cam: CameraCfg, noise: NoiseCfg | None = NoiseCfg(),
                  seed: int = 0, joint_speed: float = 0.5, dwell_s: float = 0.5) -> Scan:
    """Capture one frame at every pose of ``path``.

    Args:
        scene: the tabletop scene (robot frame).
        path: the scan path (``P`` poses); ``path.q [P, 6]`` become the joint states.
        cam: the depth camera.
        noise: noise settings (``None`` or ``enabled=False``: noise-free).
        seed: noise seed.
        joint_speed, dwell_s: capture-time model (module docstring).

    Returns:
        The :class:`Scan` (``F = P`` frames, CPU).

    Raises:
        SceneError: a path without poses.
    """
    T = _check_path(path)
    frames = render_depth(scene, cam, T)
    noisy = noise is not None and noise.enabled
    if noisy:
        frames = apply_noise(frames, cam, noise, int(seed))
    q = torch.as_tensor(path.q).detach().cpu()
    return Scan(frames, q, capture_times(q, joint_speed, dwell_s), int(seed), noisy)

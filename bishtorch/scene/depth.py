"""Ground-truth depth frames by ray casting a :class:`~bishtorch.scene.tabletop.Scene` (Open3D Embree).

Label images: ``object_id`` is ``-1`` for no return, ``0`` for the table, ``k >= 1`` for
``scene.objects[k - 1]``; ``part_label`` is ``-1`` for no return and for the table, else the object's
face label. Returns outside ``[min_range, max_range]`` (z-depth) are dropped (all channels set to "none").
"""


import numpy as np
import torch
from torch import Tensor

from bishtorch.scene.tabletop import Scene
from bishtorch.sensor.camera import CameraCfg, pixel_rays
from bishtorch.sensor.frames import NO_RETURN, Frame


def _cast(scene: Scene, cfg: CameraCfg, poses: Tensor) -> dict[str, Tensor]:
    """Cast the rays of ``poses [P, 4, 4]`` (float64) -> dict of ``[P, H, W(, 3)]`` tensors (CPU)."""
    import open3d as o3d

    rc, geom_obj, face_off, face_lab = (torch.from_numpy(x) if isinstance(x, np.ndarray) else x
                                        for x in scene.raycasting())
    H, W, P = cfg.height, cfg.width, poses.shape[0]
    rays_cam = pixel_rays(cfg, torch.float32)  # [H, W, 3], z = 1
    R = poses[:, :3, :3].float()
    # World directions [P, H*W, 3]; their camera-z component stays 1, so t_hit is the z-depth.
    dirs = rays_cam.reshape(1, -1, 3) @ R.transpose(1, 2)
    rays = torch.cat([poses[:, None, :3, 3].float().expand(P, H * W, 3), dirs], dim=-1)
    ans = rc.cast_rays(o3d.core.Tensor(rays.reshape(P, H, W, 6).numpy()))
    t_hit = torch.from_numpy(ans["t_hit"].numpy())
    gid = torch.from_numpy(ans["geometry_ids"].numpy().astype(np.int64))
    prim = torch.from_numpy(ans["primitive_ids"].numpy().astype(np.int64))
    n = torch.from_numpy(ans["primitive_normals"].numpy())
    hit = (torch.isfinite(t_hit) & (gid != rc.INVALID_ID) & (t_hit >= cfg.min_range)
           & (t_hit <= cfg.max_range))
    g = torch.where(hit, gid, 0)
    obj = torch.where(hit, geom_obj[g], NO_RETURN)
    lab = torch.where(hit, face_lab[torch.where(hit, face_off[g] + prim, 0)], NO_RETURN)
    n_cam = (torch.nn.functional.normalize(n.reshape(P, -1, 3), dim=-1) @ R).reshape(P, H, W, 3)  # R^T n
    flip = (n_cam * rays_cam).sum(-1, keepdim=True) > 0  # make normals face the camera
    n_cam = torch.where(flip, -n_cam, n_cam) * hit.unsqueeze(-1)
    return dict(depth=torch.where(hit, t_hit, 0.0), object_id=obj, part_label=lab, normal=n_cam)


def render_depth(scene: Scene, cfg: CameraCfg, pose: Tensor | np.ndarray, chunk: int = 8) -> Frame:
    """Render noise-free depth, object-id and part-label images.

    Args:
        scene: the scene.
        cfg: the camera.
        pose: ``[4, 4]`` or ``[P, 4, 4]`` camera-to-robot poses (optical frame: ``z`` forward, ``y`` down).
        chunk: poses cast per Open3D call (memory ~ ``chunk * H * W * 60`` bytes).

    Returns:
        A :class:`Frame` with shapes ``[H, W]`` (or ``[P, H, W]``); tensors on the CPU (Open3D CPU scene).
    """
    T = torch.as_tensor(pose, dtype=torch.float64).cpu()
    single = T.dim() == 2
    Tb = T.reshape(-1, 4, 4)
    parts = [_cast(scene, cfg, Tb[i:i + chunk]) for i in range(0, len(Tb), chunk)]
    out = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    frame = Frame(out["depth"], out["object_id"], out["part_label"], out["normal"], T.reshape(-1, 4, 4).clone())
    return frame[0] if single else frame

"""What the sensor produces and what fusion makes of it: depth frames, a scan, a fused surfel map (layer 1).

:class:`Frame` (a depth frame or a batch of them, with ground-truth ids and labels where simulated), :class:`Scan`
(the frames of a scan with joint states and capture times), :class:`SurfelMap` (a fused map, one row per surfel)
and :class:`SceneError`, raised by every scene stage whose input cannot go on (the message says why).
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch
from torch import Tensor

from bishtorch.sensor.camera import CameraCfg
from bishtorch.structures import SurfelCloud

__all__ = ["NO_RETURN", "Frame", "Scan", "SceneError", "SurfelMap", "stack_frames"]


NO_RETURN = -1


@dataclass
class Frame:
    """One depth frame (or a batch with leading dims ``*``).

    Attributes:
        depth: ``[*, H, W]`` float32 z-depth [m], ``0`` = no return.
        object_id: ``[*, H, W]`` int64 (``-1`` none, ``0`` table, ``k`` objects).
        part_label: ``[*, H, W]`` int64 (``-1`` none / table).
        normal: ``[*, H, W, 3]`` float32 unit surface normals in the camera frame, facing the camera
            (``0`` where no return).
        pose: ``[*, 4, 4]`` float64 camera-to-robot pose (``base_link <- camera_optical``).
    """

    depth: Tensor
    object_id: Tensor
    part_label: Tensor
    normal: Tensor
    pose: Tensor

    def __getitem__(self, i) -> "Frame":
        return Frame(self.depth[i], self.object_id[i], self.part_label[i], self.normal[i], self.pose[i])

    def __len__(self) -> int:
        return int(self.depth.shape[0]) if self.depth.dim() == 3 else 1

    def valid(self) -> Tensor:
        """``[*, H, W]`` bool, pixels with a return."""
        return self.depth > 0

    def with_(self, **kw) -> "Frame":
        return replace(self, **kw)


class SceneError(ValueError):
    """The scene pipeline cannot go on with this input (the message says why)."""


@dataclass
class Scan:
    """A simulated scan (CPU tensors; ``F`` frames of ``H x W`` pixels).

    Attributes:
        frames: batched :class:`~bishtorch.sensor.frames.Frame` ``[F, H, W]``: depth [m], per-pixel object id and
            part label, normals, and ``pose [F, 4, 4]`` (``world <- camera_optical``).
        q: ``[F, 6]`` joint states [rad] at the captures.
        times: ``[F]`` float64 capture times [s] from the start of the scan.
        seed: the noise seed (of the whole batch of frames).
        noisy: whether the noise model was applied.
    """

    frames: Frame
    q: Tensor
    times: Tensor
    seed: int = 0
    noisy: bool = True

    @property
    def poses(self) -> Tensor:
        """``[F, 4, 4]`` camera poses (``world <- camera_optical``)."""
        return self.frames.pose

    def __len__(self) -> int:
        return int(self.frames.depth.shape[0])

    def prefix(self, n: int) -> "Scan":
        """The first ``n`` frames (a partial scan along the same path), ``1 <= n <= len(self)``."""
        if not 1 <= n <= len(self):
            raise SceneError(f"prefix of {n} frames asked from a scan of {len(self)}")
        return Scan(self.frames[:n], self.q[:n], self.times[:n], self.seed, self.noisy)


@dataclass
class SurfelMap:
    """A fused scene map, one row per surfel (CPU tensors).

    Attributes:
        points: ``[N, 3]`` float32 positions, world frame.
        normals: ``[N, 3]`` float32 unit normals, oriented towards free space.
        radii: ``[N]`` float32 disk radii.
        object_id: ``[N]`` int64 (``-1`` none, ``0`` table, ``k`` = ``scene.objects[k - 1]``).
        part_label: ``[N]`` int64 (``-1`` none / table).
    """

    points: Tensor
    normals: Tensor
    radii: Tensor
    object_id: Tensor
    part_label: Tensor

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def select(self, index: Tensor) -> "SurfelMap":
        """Rows ``index`` (bool mask ``[N]`` or int64 indices)."""
        return SurfelMap(self.points[index], self.normals[index], self.radii[index], self.object_id[index],
                         self.part_label[index])

    def to_cloud(self, name: str = "map", category: str = "", label_names: tuple[str, ...] = ()) -> SurfelCloud:
        """As a :class:`SurfelCloud` whose labels are the part labels."""
        return SurfelCloud(name, category, self.points, self.normals, self.radii, self.part_label, label_names)


def stack_frames(frames: Frame | Sequence[Frame], cam: CameraCfg) -> Frame:
    """One batched :class:`Frame` ``[F, H, W]`` from a frame, a batch, or a list of them (validated)."""
    if isinstance(frames, Frame):
        frames = [frames]
    if len(frames) == 0:
        raise ValueError("no frames")
    parts = []
    for f in frames:
        d = f.depth if f.depth.dim() == 3 else f.depth[None]
        T = f.pose.reshape(-1, *f.pose.shape[-2:]) if f.pose.dim() >= 2 else f.pose
        if T.shape[-2:] != (4, 4) or T.shape[0] != d.shape[0]:
            raise ValueError(f"poses must be [4, 4] per frame, got {tuple(f.pose.shape)} for depth {tuple(d.shape)}")
        if tuple(d.shape[-2:]) != (cam.height, cam.width):
            raise ValueError(f"depth is {tuple(d.shape[-2:])}, camera is {(cam.height, cam.width)}")
        parts.append(Frame(d, f.object_id.reshape(d.shape), f.part_label.reshape(d.shape),
                           f.normal.reshape(*d.shape, 3), T))
    if len(parts) == 1:
        return parts[0]
    return Frame(*(torch.cat([getattr(p, k) for p in parts]) for k in ("depth", "object_id", "part_label", "normal",
                                                                       "pose")))

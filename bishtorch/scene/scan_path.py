"""The predefined eye-in-hand scan path: camera poses on arcs around the table centre, as joint configurations.

The paper's robot scans the tabletop along one fixed path and evaluates partial scans made of the first
25 / 50 / 75 / 100 % of it (Sec. IV, Fig. 10). Here the path is a serpentine over ``len(elevations_deg)``
arcs: arc ``i`` visits ``poses_per_arc`` look-at poses at distance ``radius`` from ``target``, at elevation
``elevations_deg[i]``, with azimuths sweeping ``azimuth_deg`` (forwards on even arcs, backwards on odd ones).
Azimuth is measured about ``target`` from the robot's ``+x`` axis, so ``180`` deg is the side facing the
robot base. Each pose is solved by damped-least-squares IK for the ``camera_optical`` frame, the first one
from several starts and each later one from its predecessor (a continuous path); the stored camera poses
are the FK of the solved joints.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor

from bishtorch.robot.kinematics import Robot, pose_error
from bishtorch.sensor.camera import look_at


@dataclass(frozen=True)
class ScanPathCfg:
    """Scan path settings (metres, degrees, robot base frame).

    Attributes:
        target: look-at point (the table centre, slightly above the top).
        radius: camera distance from ``target`` (inside the Astra-S range 0.4-2 m and Table I's 0.5-2 m).
        elevations_deg: one arc per elevation above the table plane.
        azimuth_deg: ``(start, end)`` of each arc.
        poses_per_arc: poses per arc.
        frame: robot frame placed on the poses.
        q_home: ``[6]`` joint configuration [rad] used as the first IK start (elbow up, tool down).
        ik_starts: extra random starts for the first pose.
        ik_iters: DLS iterations per solve.
        seed: seed of the random starts.
    """

    target: tuple[float, float, float] = (0.95, 0.0, 0.05)
    radius: float = 0.7
    elevations_deg: tuple[float, ...] = (65.0, 40.0)
    azimuth_deg: tuple[float, float] = (120.0, 240.0)
    poses_per_arc: int = 8
    frame: str = "camera_optical"
    q_home: tuple[float, ...] = (0.0, 0.3, -1.9, 0.0, -1.0, 0.0)
    ik_starts: int = 15
    ik_iters: int = 150
    seed: int = 0


@dataclass
class ScanPath:
    """A solved scan path.

    Attributes:
        q: ``[P, 6]`` joint configurations [rad].
        camera_poses: ``[P, 4, 4]`` FK of ``q`` (``base_link <- camera_optical``).
        goals: ``[P, 4, 4]`` the requested look-at poses.
        cfg: the settings it was made from.
    """

    q: Tensor
    camera_poses: Tensor
    goals: Tensor
    cfg: ScanPathCfg = field(default_factory=ScanPathCfg)

    def __len__(self) -> int:
        return int(self.q.shape[0])


def load_scan_cfg(path: str | Path) -> ScanPathCfg:
    """Read a ``configs/scan/*.yaml`` file into a :class:`ScanPathCfg`."""
    import yaml

    from bishtorch.config.convert import build

    return build(ScanPathCfg, yaml.safe_load(Path(path).read_text()))


def scan_goals(cfg: ScanPathCfg, dtype: torch.dtype = torch.float64, device=None) -> Tensor:
    """The look-at camera poses of the path, ``[P, 4, 4]`` (``P = len(elevations) * poses_per_arc``)."""
    target = torch.tensor(cfg.target, dtype=dtype, device=device)
    a0, a1 = cfg.azimuth_deg
    eyes = []
    for i, el in enumerate(cfg.elevations_deg):
        az = torch.linspace(a0, a1, cfg.poses_per_arc, dtype=dtype, device=device)
        az = az if i % 2 == 0 else az.flip(0)
        az, el = torch.deg2rad(az), math.radians(el)
        eyes.append(torch.stack([torch.cos(az) * math.cos(el), torch.sin(az) * math.cos(el),
                                 torch.full_like(az, math.sin(el))], dim=1) * cfg.radius + target)
    eyes = torch.cat(eyes)
    return look_at(eyes, target.expand_as(eyes))


def make_scan_path(cfg: ScanPathCfg = ScanPathCfg(), robot: Robot | None = None) -> ScanPath:
    """Solve the scan path once by IK.

    All poses are solved in one batch from ``1 + ik_starts`` starts each (``q_home`` and seeded uniform
    samples inside the limits); then, walking along the path, each pose takes the converged solution
    closest to the previous pose's (the first: closest to ``q_home``), so consecutive configurations stay
    in one IK branch where one exists.

    Args:
        cfg: settings.
        robot: the arm (default: the packaged URDF in float64 on the CPU).

    Returns:
        The path; ``q`` and ``camera_poses`` in the robot's dtype / device, ``q`` inside the joint limits.

    Raises:
        RuntimeError: a pose could not be reached within the joint limits.
    """
    robot = robot or Robot.load(dtype=torch.float64)
    dt, dev = robot.dtype, robot.device
    goals = scan_goals(cfg, dt, dev)
    P, R = goals.shape[0], 1 + cfg.ik_starts
    g = torch.Generator().manual_seed(cfg.seed)
    lo, hi = robot.joint_limits
    home = torch.tensor(cfg.q_home, dtype=dt, device=dev)
    starts = torch.cat([home[None], lo + (hi - lo) * torch.rand(R - 1, 6, generator=g, dtype=dt).to(dev)])
    q, ok = robot.inverse(goals.repeat_interleave(R, 0), cfg.frame, starts.repeat(P, 1), iters=cfg.ik_iters)
    q, ok = _with_wrist_alternatives(robot, goals, q.reshape(P, R, 6), ok.reshape(P, R), cfg.frame)
    chosen, prev = [], home
    for k in range(P):
        if not bool(ok[k].any()):
            raise RuntimeError(f"scan pose {k} unreachable within the joint limits")
        cost = (q[k] - prev).norm(dim=1) + 1e6 * (~ok[k])
        prev = q[k, int(cost.argmin())]
        chosen.append(prev)
    q = torch.stack(chosen)
    return ScanPath(q=q, camera_poses=robot.frame_pose(q, cfg.frame), goals=goals, cfg=cfg)


def _with_wrist_alternatives(robot: Robot, goals: Tensor, q: Tensor, ok: Tensor, frame: str,
                             tol: float = 1e-4) -> tuple[Tensor, Tensor]:
    """Add the equivalent wrist configurations of each solution: ``(q4 + a pi, (-1)^a q5, q6 + b pi)``
    for ``a in {-1, 0, 1}``, ``b`` in ``{-2, ..., 2}`` with ``a + b`` even, kept only when inside the limits
    and placing ``frame`` on the goal (checked by FK). ``q [P, R, 6]``, ``ok [P, R]`` -> ``[P, R', 6]``, ``[P, R']``."""
    P, R, _ = q.shape
    alts = []
    for a in (-1, 0, 1):
        for b in (-2, -1, 0, 1, 2):
            if (a + b) % 2:
                continue
            qa = q.clone()
            qa[..., 3] += a * math.pi
            qa[..., 4] *= (-1) ** a
            qa[..., 5] += b * math.pi
            alts.append(qa)
    qa = torch.cat(alts, dim=1)  # [P, R', 6]
    Ra = qa.shape[1]
    err = pose_error(robot.frame_pose(qa.reshape(-1, 6), frame), goals.repeat_interleave(Ra, 0))
    good = (err.norm(dim=1) < tol).reshape(P, Ra) & robot.within_limits(qa) & ok.repeat(1, Ra // R)
    return qa, good


def partial_path(path: ScanPath, fraction: float) -> ScanPath:
    """The first ``ceil(fraction * P)`` poses of ``path`` (at least one), e.g. ``fraction`` in 0.25 ... 1."""
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    n = max(1, math.ceil(fraction * len(path) - 1e-9))
    return ScanPath(q=path.q[:n], camera_poses=path.camera_poses[:n], goals=path.goals[:n], cfg=path.cfg)

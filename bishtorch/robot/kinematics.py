"""Batch-first adapter over pytorch-kinematics for the arm of :mod:`bishtorch.robot.urdf`.

pytorch-kinematics puts the batch on the second axis of ``forward_kinematics_tensor`` and treats mimic
joints as independent DOFs; this wrapper hides both: callers pass the six arm joints ``q [B, 6]`` (plus an
optional gripper opening) and get ``[B, 4, 4]`` transforms from ``base_link`` to each frame.
"""

import contextlib
import io
from pathlib import Path

import pytorch_kinematics as pk
import pytorch_kinematics.transforms as tf
import pytorch_kinematics.urdf as pk_urdf
import torch
from torch import Tensor

from bishtorch.robot.urdf import ARM_JOINTS, DEFAULT_URDF

FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")


def _convert_transform64(origin) -> tf.Transform3d:
    """float64 twin of ``pytorch_kinematics.urdf._convert_transform`` (which hard-codes float32 rpy)."""
    if origin is None:
        return tf.Transform3d(dtype=torch.float64)
    rpy = torch.tensor(origin.rpy, dtype=torch.float64)
    return tf.Transform3d(rot=tf.quaternion_from_euler(rpy, "sxyz"), pos=torch.tensor(origin.xyz, dtype=torch.float64),
                          dtype=torch.float64)


def _parse(urdf_text: str) -> pk.Chain:
    """Parse a URDF with joint offsets kept in float64 and stdout silenced (``Unknown tag`` lines).

    pytorch-kinematics 0.10 builds every joint origin from float32 roll-pitch-yaw, which leaves ~1e-7 m
    errors after ``.to(float64)``; its converter is swapped for a float64 one while parsing.
    """
    saved = pk_urdf._convert_transform
    pk_urdf._convert_transform = _convert_transform64
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            # Same steps as pk.build_chain_from_urdf, but the Chain is created in float64.
            robot = pk_urdf.URDF.from_xml_string(urdf_text)
            children = {j.child for j in robot.joints}
            root_link = next(robot.link_map[j.parent] for j in robot.joints if j.parent not in children)
            root = pk_urdf.frame.Frame(root_link.name)
            root.joint = pk_urdf.frame.Joint()
            root.link = pk_urdf.frame.Link(root_link.name, _convert_transform64(root_link.origin), [])
            root.children = pk_urdf._build_chain_recurse(root, robot.link_map, robot.joints)
            return pk.Chain(root, dtype=torch.float64)
    finally:
        pk_urdf._convert_transform = saved


class Robot:
    """Forward kinematics, Jacobians and damped-least-squares IK of the 6-DOF arm.

    Attributes:
        chain: the full pytorch-kinematics chain (arm + fingers).
        frames: names of all frames (links).
        q_lower, q_upper: ``[6]`` arm joint limits [rad].
        finger_upper: upper limit of one finger joint [m] (half the stroke).
    """

    def __init__(self, urdf_text: str, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32):
        self._urdf = urdf_text
        self.device, self.dtype = torch.device(device), dtype
        self.chain = _parse(urdf_text).to(dtype=dtype, device=self.device)
        names = self.chain.get_joint_parameter_names()
        if tuple(names[:6]) != ARM_JOINTS or tuple(names[6:]) != FINGER_JOINTS:
            raise ValueError(f"unexpected joint order {names}")
        self.frames: tuple[str, ...] = tuple(f.name for f in self.chain.get_links()) if hasattr(
            self.chain, "get_links") else tuple(self.chain.get_frame_names(exclude_fixed=False))
        lo, hi = self.chain.get_joint_limits()
        lim = torch.tensor([lo, hi], dtype=dtype, device=self.device)
        self.q_lower, self.q_upper = lim[0, :6].clone(), lim[1, :6].clone()
        self.finger_upper = float(hi[6])
        self._serial: dict[str, pk.SerialChain] = {}

    @classmethod
    def load(cls, urdf_path: str | Path | None = None, device: torch.device | str = "cpu",
             dtype: torch.dtype = torch.float32) -> "Robot":
        """Load a URDF (default: the packaged ``comau_smart_six.urdf``)."""
        return cls(Path(urdf_path or DEFAULT_URDF).read_text(), device, dtype)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> "Robot":
        """A copy on another device / dtype (the chain is rebuilt, so nothing is left behind)."""
        return Robot(self._urdf, device if device is not None else self.device, dtype or self.dtype)

    @property
    def urdf_text(self) -> str:
        """The URDF the robot was built from (its collision primitives give the planner's spheres)."""
        return self._urdf

    @property
    def joint_limits(self) -> tuple[Tensor, Tensor]:
        """``(lower [6], upper [6])`` arm joint limits [rad]."""
        return self.q_lower, self.q_upper

    def within_limits(self, q: Tensor, tol: float = 1e-9) -> Tensor:
        """``q [..., 6]`` -> ``[...]`` bool, True where every joint is inside its limits (``tol`` rad slack)."""
        return ((q >= self.q_lower - tol) & (q <= self.q_upper + tol)).all(-1)

    def _full(self, q: Tensor, opening: Tensor | float | None) -> Tensor:
        if q.shape[-1] != 6 or q.dim() != 2:
            raise ValueError(f"expected q of shape [B, 6], got {tuple(q.shape)}")
        s = torch.zeros(q.shape[0], 1, dtype=q.dtype, device=q.device)
        if opening is not None:
            s = s + torch.as_tensor(opening, dtype=q.dtype, device=q.device).reshape(-1, 1) / 2
        return torch.cat([q, s, s], dim=1)  # finger_right mimics finger_left

    def forward(self, q: Tensor, frames: list[str] | tuple[str, ...] | None = None,
                opening: Tensor | float | None = None) -> dict[str, Tensor]:
        """Forward kinematics.

        Args:
            q: ``[B, 6]`` arm joint angles [rad], on this robot's device / dtype.
            frames: frame names to return (default: all).
            opening: gripper opening [m], scalar or ``[B]`` (default 0 = closed).

        Returns:
            ``{frame: [B, 4, 4]}`` transforms ``base_link <- frame``.
        """
        out = self.chain.forward_kinematics(self._full(q, opening))
        names = frames if frames is not None else list(out)
        missing = [n for n in names if n not in out]
        if missing:
            raise KeyError(f"unknown frame(s) {missing}; known: {sorted(out)}")
        return {n: out[n].get_matrix() for n in names}

    def frame_pose(self, q: Tensor, frame: str) -> Tensor:
        """``q [B, 6]`` -> ``[B, 4, 4]`` pose of one frame."""
        return self.forward(q, [frame])[frame]

    def _serial_chain(self, frame: str) -> pk.SerialChain:
        if frame not in self._serial:
            sc = pk.SerialChain(self.chain, frame, "base_link", dtype=self.dtype, device=self.device)
            if tuple(sc.get_joint_parameter_names()) != ARM_JOINTS:
                raise ValueError(f"frame {frame!r} does not depend on exactly the six arm joints")
            self._serial[frame] = sc
        return self._serial[frame]

    def jacobian(self, q: Tensor, frame: str = "camera_optical") -> Tensor:
        """Geometric Jacobian of ``frame``'s origin in the base frame.

        Args:
            q: ``[B, 6]`` arm joints.
            frame: a frame rigidly attached to ``link_6`` (e.g. ``flange``, ``grasp_frame``, ``camera_optical``).

        Returns:
            ``[B, 6, 6]``: rows ``(vx, vy, vz, wx, wy, wz)``, columns the joints.
        """
        return self._serial_chain(frame).jacobian(q)

    def inverse(self, target: Tensor, frame: str = "camera_optical", q0: Tensor | None = None,
                iters: int = 200, damping: float = 0.05, tol_pos: float = 1e-5,
                tol_rot: float = 1e-4) -> tuple[Tensor, Tensor]:
        """Damped-least-squares IK with joint-limit clamping, batched over goals.

        Args:
            target: ``[B, 4, 4]`` goal poses of ``frame`` in the base frame.
            frame: the frame to place.
            q0: ``[B, 6]`` initial guesses (default: the middle of the limits).
            iters: iterations.
            damping: Levenberg-Marquardt damping ``lambda`` (the step is ``J^T (J J^T + lambda^2 I)^-1 e``).
            tol_pos, tol_rot: convergence tolerances [m], [rad].

        Returns:
            ``(q [B, 6], converged [B] bool)``; every returned ``q`` is inside the joint limits.
        """
        B = target.shape[0]
        q = (0.5 * (self.q_lower + self.q_upper)).expand(B, 6).clone() if q0 is None else q0.clone()
        eye = torch.eye(6, dtype=q.dtype, device=q.device)
        for _ in range(iters):
            T = self.frame_pose(q, frame)
            err = pose_error(T, target)  # [B, 6]
            ok = (err[:, :3].norm(dim=1) < tol_pos) & (err[:, 3:].norm(dim=1) < tol_rot)
            if bool(ok.all()):
                break
            J = self.jacobian(q, frame)
            JJt = J @ J.transpose(1, 2) + damping ** 2 * eye
            dq = (J.transpose(1, 2) @ torch.linalg.solve(JJt, err.unsqueeze(-1))).squeeze(-1)
            dq = torch.where(ok.unsqueeze(1), torch.zeros_like(dq), dq)
            q = torch.minimum(torch.maximum(q + dq, self.q_lower), self.q_upper)
        err = pose_error(self.frame_pose(q, frame), target)
        ok = (err[:, :3].norm(dim=1) < tol_pos) & (err[:, 3:].norm(dim=1) < tol_rot)
        return q, ok


def pose_error(T: Tensor, target: Tensor) -> Tensor:
    """``[B, 4, 4]`` current and goal poses -> ``[B, 6]`` error ``(dp, rotation vector of R_goal R^T)``."""
    dp = target[:, :3, 3] - T[:, :3, 3]
    R = target[:, :3, :3] @ T[:, :3, :3].transpose(1, 2)
    return torch.cat([dp, rotation_vector(R)], dim=1)


def rotation_vector(R: Tensor) -> Tensor:
    """``[B, 3, 3]`` rotations -> ``[B, 3]`` axis-angle vectors (stable near 0 and pi)."""
    cos = ((R.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1.0, 1.0)
    angle = torch.acos(cos)
    axis = torch.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], dim=1)
    sin = torch.sin(angle)
    small = sin.abs() < 1e-6
    vec = axis * torch.where(small, 0.5 * torch.ones_like(angle), angle / (2 * sin.clamp_min(1e-12))).unsqueeze(1)
    # Near pi: axis from the largest diagonal entry of (R + I) / 2.
    near_pi = small & (cos < 0)
    if bool(near_pi.any()):
        M = (R[near_pi] + torch.eye(3, dtype=R.dtype, device=R.device)) / 2
        k = M.diagonal(dim1=1, dim2=2).argmax(-1)
        col = M[torch.arange(M.shape[0]), :, k]
        col = col / col.norm(dim=1, keepdim=True).clamp_min(1e-12)
        vec[near_pi] = col * torch.pi
    return vec


def link_poses(robot: Robot, q: Tensor, opening: Tensor | float | None = None) -> Tensor:
    """Batch-first FK of every frame in one ``forward_kinematics_tensor`` call (differentiable in ``q``).

    Args:
        robot: the arm.
        q: ``[B, 6]`` arm joints [rad].
        opening: gripper opening [m], scalar or ``[B]`` (default 0 = closed).

    Returns:
        ``[B, F, 4, 4]`` transforms ``base_link <- frame``, frames in the order of ``robot.frames``.
    """
    out = robot.chain.forward_kinematics_tensor(robot._full(q, opening))  # [F, B, 4, 4]
    idx = [robot.chain.frame_to_idx[n] for n in robot.frames]
    return out[idx].transpose(0, 1)


def jacobian_and_pose(robot: Robot, q: Tensor, frame: str = "grasp_frame") -> tuple[Tensor, Tensor]:
    """``q [B, 6]`` -> ``(J [B, 6, 6], T [B, 4, 4])``: :meth:`Robot.jacobian` and the pose of ``frame`` from
    one FK pass (what a DLS iteration needs)."""
    return robot._serial_chain(frame).jacobian(q, ret_eef_pose=True)

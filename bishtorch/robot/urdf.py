"""URDF generator for a 6-DOF arm modelled on the Comau SMART SiX 6-1.4, with a parallel gripper and an
eye-in-hand depth camera.

Kinematics come from the modified-DH table of ``reference_notes.md`` D.1 (Craig convention: the transform
from frame ``i-1`` to frame ``i`` is ``Rx(alpha) Tx(a) Rz(theta + offset) Tz(d)``). That table agrees across
three independent public sources but was not checked against a Comau document; the joint limits, the
link radii, the gripper and the camera mount are this project's assumptions (see :class:`UrdfCfg`).

Each DH row becomes one revolute joint whose origin is ``Tx(a) Rx(alpha) Rz(offset) Tz(d)`` and whose
axis is ``z``: because ``Rz(q)`` commutes with ``Rz(offset) Tz(d)``, the child link frame ``link_i`` is
exactly DH frame ``i``. Frames, child of parent:

    base_link -> link_1 ... link_6 (revolute joint_1 ... joint_6)
    link_6 -> flange (fixed, DH row 7: Rx(pi) Rz(pi); z out of the tool flange)
    flange -> gripper_base (fixed) -> finger_left / finger_right (prismatic, finger_right mimics finger_left)
    gripper_base -> grasp_frame (fixed: centre of the closing region, z = approach, y = closing direction)
    gripper_base -> camera_optical (fixed: z forward along the approach axis, x right, y down)

Usage:
    >>> from bishtorch.robot.urdf import UrdfCfg, urdf_string
    >>> "camera_optical" in urdf_string(UrdfCfg())
    True
"""

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

DEFAULT_URDF = Path(__file__).parent / "assets" / "comau_smart_six.urdf"
ARM_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))

# Modified DH rows (alpha, a [m], d [m], theta offset), reference_notes.md D.1; row 7 is the fixed flange flip.
SMART_SIX_MDH: tuple[tuple[float, float, float, float], ...] = (
    (math.pi, 0.0, -0.450, 0.0),
    (math.pi / 2, 0.150, 0.0, -math.pi / 2),
    (math.pi, 0.590, 0.0, math.pi / 2),
    (-math.pi / 2, 0.130, -0.64707, 0.0),
    (-math.pi / 2, 0.0, 0.0, 0.0),
    (math.pi / 2, 0.0, -0.095, 0.0),
)
SMART_SIX_FLANGE_MDH = (math.pi, 0.0, 0.0, math.pi)

# Joint limits [rad] in the sign convention of the DH table above. ASSUMED: the magnitudes follow the
# published SMART SiX ranges as remembered (axis 1 +-170 deg, axis 4 +-210 deg, axis 5 +-130 deg; axis 6 is
# multi-turn and is cut to +-360 deg), but neither the datasheet nor the controller's sign convention was
# available, so axes 2 and 3 use generous symmetric-ish ranges that keep the scan path reachable.
SMART_SIX_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-170.0, 170.0), (-85.0, 155.0), (-170.0, 170.0), (-210.0, 210.0), (-130.0, 130.0), (-360.0, 360.0),
)


def mdh_transform(alpha: float, a: float, d: float, theta: float) -> np.ndarray:
    """Modified-DH link transform ``Rx(alpha) Tx(a) Rz(theta) Tz(d)`` as a ``[4, 4]`` float64 matrix."""
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


@dataclass(frozen=True)
class GripperCfg:
    """Parallel gripper on the flange (all lengths in metres; assumed, sized like a small industrial gripper).

    Attributes:
        body_size: ``(x, y, z)`` of the gripper housing box; ``z`` is along the approach axis.
        finger_size: ``(x, y, z)`` of one finger box.
        max_opening: full stroke; each finger travels ``[0, max_opening / 2]`` from the closed position.
        closed_gap: gap between the fingers at joint value 0.
    """

    body_size: tuple[float, float, float] = (0.06, 0.12, 0.08)
    finger_size: tuple[float, float, float] = (0.02, 0.012, 0.06)
    max_opening: float = 0.08
    closed_gap: float = 0.0


@dataclass(frozen=True)
class CameraMountCfg:
    """Hand-eye transform of the depth camera, in the ``gripper_base`` frame (assumed values).

    Attributes:
        xyz: optical centre position [m]; default: on the housing's ``-x`` side, near its top.
        rpy: URDF roll-pitch-yaw of ``camera_optical`` [rad]. The default ``(0, 0, pi/2)`` looks along the
            approach axis (gripper ``z``) with image ``x`` (right) along gripper ``y`` (the long side of the
            camera housing parallel to the finger closing direction) and image ``y`` (down) along gripper ``-x``.
        body_size: ``(x, y, z)`` of the camera housing box (collision only); Astra-S-like 0.165 x 0.03 x 0.04.
    """

    xyz: tuple[float, float, float] = (-0.07, 0.0, 0.02)
    rpy: tuple[float, float, float] = (0.0, 0.0, math.pi / 2)
    body_size: tuple[float, float, float] = (0.03, 0.165, 0.04)


@dataclass(frozen=True)
class UrdfCfg:
    """Everything the URDF is generated from.

    Attributes:
        name: robot name.
        mdh: six modified-DH rows ``(alpha, a, d, theta_offset)``.
        flange_mdh: the fixed row 7.
        limits_deg: ``(lower, upper)`` per arm joint, degrees.
        velocity: per arm joint [rad/s] (assumed, of the order of the SiX's published speeds).
        effort: per arm joint [N m] (placeholder).
        link_radius: collision cylinder radius per moving link [m] (assumed).
        gripper: gripper geometry.
        camera: camera mount.
    """

    name: str = "comau_smart_six"
    mdh: tuple[tuple[float, float, float, float], ...] = SMART_SIX_MDH
    flange_mdh: tuple[float, float, float, float] = SMART_SIX_FLANGE_MDH
    limits_deg: tuple[tuple[float, float], ...] = SMART_SIX_LIMITS_DEG
    velocity: tuple[float, ...] = (2.44, 2.44, 2.44, 7.85, 6.28, 9.6)
    effort: tuple[float, ...] = (500.0, 500.0, 300.0, 50.0, 50.0, 30.0)
    link_radius: tuple[float, ...] = (0.14, 0.10, 0.09, 0.07, 0.06, 0.045)
    gripper: GripperCfg = field(default_factory=GripperCfg)
    camera: CameraMountCfg = field(default_factory=CameraMountCfg)


def _fmt(x: float) -> str:
    return f"{x:.15g}" if abs(x) > 1e-15 else "0"


def _origin(T: np.ndarray) -> str:
    """``<origin>`` for a rigid ``[4, 4]`` transform (URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    with warnings.catch_warnings():  # gimbal lock (pitch = +-pi/2) still gives an exact decomposition
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    return (f'<origin xyz="{" ".join(_fmt(v) for v in T[:3, 3])}" '
            f'rpy="{" ".join(_fmt(v) for v in rpy)}"/>')


def _segment_cylinder(p: np.ndarray, radius: float) -> str:
    """A ``<collision>`` cylinder from the link origin to point ``p`` (link frame); empty if ``p`` ~ 0."""
    length = float(np.linalg.norm(p))
    if length < 1e-6:
        return ""
    z = p / length
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = 0.5 * p
    return (f"<collision>{_origin(T)}<geometry><cylinder radius=\"{_fmt(radius)}\" "
            f"length=\"{_fmt(length)}\"/></geometry></collision>")


def _box(xyz, size) -> str:
    T = np.eye(4)
    T[:3, 3] = xyz
    return f"<collision>{_origin(T)}<geometry><box size=\"{' '.join(_fmt(s) for s in size)}\"/></geometry></collision>"


def _link(name: str, collisions: list[str], mass: float = 1.0) -> str:
    body = "".join(c for c in collisions if c)
    inertial = (f'<inertial><mass value="{_fmt(mass)}"/>'
                '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')
    return f"  <link name={quoteattr(name)}>{inertial}{body}</link>\n"


def urdf_string(cfg: UrdfCfg = UrdfCfg()) -> str:
    """Generate the URDF text.

    Collision geometry is primitive only: one cylinder per link from its origin towards the next joint
    origin (the DH offsets ``a`` and ``d``), a base cylinder, boxes for the gripper housing, fingers and
    camera, a sphere on the wrist centre.

    Args:
        cfg: the settings.

    Returns:
        The URDF document as a string.
    """
    if len(cfg.mdh) != 6 or len(cfg.limits_deg) != 6:
        raise ValueError("expected six DH rows and six joint limits")
    T_rows = [mdh_transform(al, a, d, off) for al, a, d, off in cfg.mdh]
    out = [f'<?xml version="1.0"?>\n<!-- Generated by bishtorch.robot.urdf; do not edit by hand. -->\n'
           f"<robot name={quoteattr(cfg.name)}>\n"]
    # Base: a pedestal cylinder from the floor up to joint 1's origin height (the shoulder, 0.45 m).
    shoulder_h = float(-cfg.mdh[0][2] * math.cos(cfg.mdh[0][0]))
    out.append(_link("base_link", [_segment_cylinder(np.array([0.0, 0.0, shoulder_h]), 0.16)], 50.0))
    for i in range(6):
        # Collision: from link_i's origin to link_{i+1}'s origin (expressed in link_i, at q = 0).
        nxt = T_rows[i + 1][:3, 3] if i + 1 < 6 else np.zeros(3)
        shapes = [_segment_cylinder(nxt, cfg.link_radius[i])]
        if i in (3, 4):  # the wrist links have zero DH length: a housing sphere on the wrist centre
            shapes.append(f"<collision><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/><geometry>"
                          f"<sphere radius=\"{_fmt(cfg.link_radius[i] * 1.1)}\"/></geometry></collision>")
        if i == 5:
            fl = mdh_transform(*cfg.flange_mdh[:3], cfg.flange_mdh[3])
            shapes.append(_segment_cylinder(fl[:3, 3] + np.array([0.0, 0.0, -0.02]), cfg.link_radius[5]))
        out.append(_link(f"link_{i + 1}", shapes, 10.0 / (i + 1)))
    for i in range(6):
        al, a, d, off = cfg.mdh[i]
        lo, hi = (math.radians(v) for v in cfg.limits_deg[i])
        parent = "base_link" if i == 0 else f"link_{i}"
        out.append(f'  <joint name="joint_{i + 1}" type="revolute"><parent link="{parent}"/>'
                   f'<child link="link_{i + 1}"/>{_origin(mdh_transform(al, a, d, off))}<axis xyz="0 0 1"/>'
                   f'<limit lower="{_fmt(lo)}" upper="{_fmt(hi)}" velocity="{_fmt(cfg.velocity[i])}" '
                   f'effort="{_fmt(cfg.effort[i])}"/></joint>\n')
    out.append(_link("flange", [], 0.1))
    out.append(f'  <joint name="flange_joint" type="fixed"><parent link="link_6"/><child link="flange"/>'
               f"{_origin(mdh_transform(*cfg.flange_mdh[:3], cfg.flange_mdh[3]))}</joint>\n")

    g = cfg.gripper
    bx, by, bz = g.body_size
    fx, fy, fz = g.finger_size
    out.append(_link("gripper_base", [_box((0.0, 0.0, bz / 2), g.body_size)], 1.0))
    out.append('  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper_base"/>'
               '<origin xyz="0 0 0" rpy="0 0 0"/></joint>\n')
    # Fingers: boxes below the housing; joint value s opens each finger by s along -+y.
    half_gap = g.closed_gap / 2 + fy / 2
    stroke = g.max_opening / 2
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out.append(_link(f"finger_{side}", [_box((0.0, 0.0, fz / 2), g.finger_size)], 0.1))
        mimic = '<mimic joint="finger_left_joint" multiplier="1" offset="0"/>' if side == "right" else ""
        out.append(f'  <joint name="finger_{side}_joint" type="prismatic"><parent link="gripper_base"/>'
                   f'<child link="finger_{side}"/><origin xyz="0 {_fmt(sign * half_gap)} {_fmt(bz)}" rpy="0 0 0"/>'
                   f'<axis xyz="0 {_fmt(sign)} 0"/><limit lower="0" upper="{_fmt(stroke)}" velocity="0.1" '
                   f'effort="100"/>{mimic}</joint>\n')
    # grasp_frame: centre of the closing region (between the fingers, halfway along them).
    out.append(_link("grasp_frame", [], 0.0))
    out.append(f'  <joint name="grasp_frame_joint" type="fixed"><parent link="gripper_base"/>'
               f'<child link="grasp_frame"/><origin xyz="0 0 {_fmt(bz + fz / 2)}" rpy="0 0 0"/></joint>\n')
    c = cfg.camera
    out.append(_link("camera_optical", [_box((0.0, 0.0, -c.body_size[2] / 2 - 0.002),
                                              (c.body_size[1], c.body_size[0], c.body_size[2]))], 0.3))
    out.append(f'  <joint name="camera_joint" type="fixed"><parent link="gripper_base"/><child link="camera_optical"/>'
               f'<origin xyz="{" ".join(_fmt(v) for v in c.xyz)}" rpy="{" ".join(_fmt(v) for v in c.rpy)}"/></joint>\n')
    out.append("</robot>\n")
    return "".join(out)


def write_urdf(path: str | Path = DEFAULT_URDF, cfg: UrdfCfg = UrdfCfg()) -> Path:
    """Write :func:`urdf_string` to ``path`` (default: the packaged asset) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf_string(cfg))
    return path


if __name__ == "__main__":
    print(write_urdf())

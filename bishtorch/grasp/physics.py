"""Physics check of a chosen grasp in MuJoCo (headless): close the hand, lift it, see whether the object comes along.

The model (:func:`grasp_model_xml`, built as MJCF text; ``mujoco`` is imported lazily, only here):

- **table**: a static box whose top is at ``PhysicsCfg.table_height``;
- **object**: one free body; its :class:`Piece` s are MuJoCo primitives (box, cylinder, sphere, capsule) where the
  part is one, else mesh geoms. A MuJoCo mesh geom collides as its **convex hull**, so a part mesh is first split
  into its connected components (:func:`pieces_from_mesh`: the procedural objects' parts are separate closed
  sub-meshes, e.g. the four legs); a non-convex component (a cup's handle loop) becomes its hull, or, with
  ``decompose="coacd"``, CoACD's convex pieces (cached on disk). Every geom keeps its part label. The object's mass is
  ``PhysicsCfg.object_mass`` (uniform density over the pieces' volumes);
- **hand** (:class:`~bishtorch.grasp.hand.HandCfg`, hand frame: ``x`` approach, ``y`` closing, ``z`` hand axis,
  origin at the finger base): a palm box behind ``x = 0`` and two finger boxes on slide joints along ``y``, driven
  by force-limited position actuators. The hand is a **free body welded to a mocap target** (fingers under a
  mocap body would get zero velocity and slip), gravity-compensated. Friction: elliptic cones, ``impratio = 10``
  and ``noslip_iterations = 10`` (without them the object creeps out of the grasp).

The episode (:func:`simulate_grasp`): settle, close the fingers, lift the target ``PhysicsCfg.lift`` (10 cm)
straight up, hold. Success: the object's centre of mass rose by at least ``min_lift_fraction * lift`` and the
fingers touch the requested part at the end. Every outcome is a :class:`PhysicsResult` with a named cause
(:data:`CAUSES`); a model that fails to compile is :data:`COMPILE_FAILED`, not an exception.

>>> import numpy as np
>>> cyl = Piece(label=0, kind="cylinder", size=(0.03, 0.06), pose=_translation((0.9, 0.0, 0.06)))
>>> res = simulate_grasp([cyl], side_grasp((0.9, 0.0, 0.06), depth=0.045), part=0)  # doctest: +SKIP
"""

import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from bishtorch.grasp.hand import HandCfg
from bishtorch.paths import cache_dir

__all__ = ["CAUSES", "COMPILE_FAILED", "HAND_COLLISION", "NOT_LIFTED", "NO_CONTACT", "PART_NOT_TOUCHED",
           "SIM_UNSTABLE", "SUCCESS", "PhysicsCfg", "PhysicsResult", "Piece", "grasp_model_xml", "pieces_from_mesh",
           "side_grasp", "simulate_grasp"]

SUCCESS = "success"
COMPILE_FAILED = "model failed to compile"
HAND_COLLISION = "hand in collision at the grasp pose"
NO_CONTACT = "fingers closed on air"
NOT_LIFTED = "object not lifted"
PART_NOT_TOUCHED = "requested part not touched"
SIM_UNSTABLE = "simulation unstable"
CAUSES = (SUCCESS, COMPILE_FAILED, HAND_COLLISION, NO_CONTACT, NOT_LIFTED, PART_NOT_TOUCHED, SIM_UNSTABLE)

_PRIMITIVES = ("box", "cylinder", "sphere", "capsule")


@dataclass(frozen=True)
class Piece:
    """One collision piece of the object.

    Attributes:
        label: part label of the piece.
        kind: ``box``, ``cylinder``, ``sphere``, ``capsule`` or ``mesh``.
        size: MuJoCo geom size of a primitive (half sizes: box ``(hx, hy, hz)``, cylinder / capsule
            ``(radius, half_length)`` along the geom ``z``, sphere ``(radius,)``); unused for meshes.
        pose: ``[4, 4]`` world <- geom (for a mesh: applied to ``vertices``).
        vertices: ``[V, 3]`` mesh vertices in the geom frame (``kind = "mesh"``; MuJoCo takes their convex hull).
    """

    label: int
    kind: Literal["box", "cylinder", "sphere", "capsule", "mesh"]
    size: tuple[float, ...] = ()
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    vertices: np.ndarray | None = None

    def volume(self) -> float:
        """Volume of the geom as MuJoCo collides it (a mesh: its convex hull) [m^3]."""
        s = self.size
        if self.kind == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.kind == "cylinder":
            return math.pi * s[0] ** 2 * 2 * s[1]
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * s[0] ** 3
        if self.kind == "capsule":
            return math.pi * s[0] ** 2 * 2 * s[1] + 4.0 / 3.0 * math.pi * s[0] ** 3
        from scipy.spatial import ConvexHull

        return float(ConvexHull(np.asarray(self.vertices, np.float64)).volume)


@dataclass(frozen=True)
class PhysicsCfg:
    """Simulation settings (SI units).

    Attributes:
        timestep: integration step [s].
        table_height: ``z`` of the table top [m]; table_half_size: its ``(x, y)`` half extent about the object.
        object_mass: total object mass [kg].
        friction: sliding friction coefficient (object, fingers, table).
        finger_force: largest closing force of each finger [N]; finger_kp: position gain [N/m].
        hand_mass: mass of the palm [kg] (fingers: a tenth each); the hand is gravity-compensated.
        settle_time, close_time, lift_time, hold_time: episode phases [s].
        lift: how far the hand rises [m].
        min_lift_fraction: success when the object's centre of mass rose at least this fraction of ``lift``.
        max_start_penetration: a hand geom deeper than this in the object or the table at the start is
            :data:`HAND_COLLISION` [m].
    """

    timestep: float = 0.002
    table_height: float = 0.0
    table_half_size: float = 0.5
    object_mass: float = 0.2
    friction: float = 1.0
    finger_force: float = 20.0
    finger_kp: float = 1000.0
    hand_mass: float = 0.5
    settle_time: float = 0.1
    close_time: float = 0.5
    lift_time: float = 0.8
    hold_time: float = 0.3
    lift: float = 0.10
    min_lift_fraction: float = 0.8
    max_start_penetration: float = 0.002


@dataclass
class PhysicsResult:
    """Outcome of one simulated grasp.

    Attributes:
        cause: :data:`SUCCESS` or the failure cause (one of :data:`CAUSES`).
        message: what happened, in words.
        rise: how far the object's centre of mass rose [m] (``nan`` when the simulation did not run).
        touched_parts: part labels the fingers touch at the end (sorted).
        contacts_after_close: finger-object contacts when the fingers had closed.
        steps: simulation steps run; seconds: wall time (``compile``, ``simulate``).
    """

    cause: str
    message: str = ""
    rise: float = math.nan
    touched_parts: tuple[int, ...] = ()
    contacts_after_close: int = 0
    steps: int = 0
    seconds: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.cause == SUCCESS


def _translation(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


def side_grasp(center, depth: float = 0.045, approach=(1.0, 0.0, 0.0), closing=(0.0, 1.0, 0.0)) -> np.ndarray:
    """``[4, 4]`` world <- hand pose whose finger region holds ``center`` at ``depth`` along the approach (hand
    ``x`` = ``approach``, ``y`` = ``closing``, ``z = x cross y``). A helper for tests and examples."""
    x, y = np.asarray(approach, np.float64), np.asarray(closing, np.float64)
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, np.cross(x, y)
    T[:3, 3] = np.asarray(center, np.float64) - depth * x
    return T


def _quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> MuJoCo quaternion ``(w, x, y, z)``."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _fmt(v) -> str:
    return " ".join(f"{float(a):.9g}" for a in np.ravel(v))


def pieces_from_mesh(vertices: np.ndarray, faces: np.ndarray, face_labels: np.ndarray, pose: np.ndarray | None = None,
                     decompose: Literal["hull", "coacd"] = "hull", min_faces: int = 4, convex_tol: float = 0.9,
                     coacd_threshold: float = 0.05, cache: Path | None = None) -> list[Piece]:
    """Mesh pieces of a part-labelled mesh: one per connected component of each label, or, with
    ``decompose="coacd"``, CoACD's convex pieces of every component whose volume is below ``convex_tol`` of its
    hull's (a handle loop); MuJoCo collides each piece as its convex hull (module docstring).

    Args:
        vertices, faces, face_labels: the mesh (e.g. a :class:`~bishtorch.structures.LabeledMesh` in its canonical
            frame, so that the cache serves every placement of the object).
        pose: ``[4, 4]`` world <- mesh (default identity), stored in the pieces.
        decompose: ``hull`` (fast) or ``coacd`` (needs the ``coacd`` package; seconds per non-convex component,
            cached).
        min_faces: components with fewer faces are dropped.
        convex_tol: volume / hull-volume ratio at or above which a component counts as convex.
        coacd_threshold: CoACD's concavity threshold.
        cache: folder of the CoACD results (default ``<cache>/coacd``, :func:`bishtorch.paths.cache_dir`).
    """
    import trimesh
    from scipy.spatial import ConvexHull, QhullError

    pose = np.eye(4) if pose is None else np.asarray(pose, np.float64)
    out = []
    for lab in np.unique(face_labels):
        sub = trimesh.Trimesh(vertices, faces[face_labels == lab], process=False)
        for comp in sub.split(only_watertight=False):
            if len(comp.faces) < min_faces:
                continue
            v = np.asarray(comp.vertices, np.float64)
            try:  # only the hull's vertices: what MuJoCo keeps anyway, and a much shorter MJCF text
                hull = ConvexHull(v)
            except QhullError:  # flat or degenerate: left to MuJoCo (its compile error is a named failure)
                out.append(Piece(int(lab), "mesh", pose=pose, vertices=v))
                continue
            if decompose == "coacd" and abs(comp.volume) < convex_tol * hull.volume:
                for cv in _coacd_pieces(v, np.asarray(comp.faces), coacd_threshold, cache):
                    out.append(Piece(int(lab), "mesh", pose=pose, vertices=cv))
            else:
                out.append(Piece(int(lab), "mesh", pose=pose, vertices=v[hull.vertices]))
    return out


def _coacd_pieces(v: np.ndarray, f: np.ndarray, threshold: float, cache: Path | None) -> list[np.ndarray]:
    """CoACD's convex pieces (vertex arrays) of one closed mesh, cached by the mesh's bytes and the settings."""
    import coacd

    key = hashlib.sha1(np.ascontiguousarray(v, np.float64).tobytes() + np.ascontiguousarray(f, np.int64).tobytes()
                       + f"{threshold}|coacd-1.0.14".encode()).hexdigest()
    folder = Path(cache) if cache is not None else cache_dir() / "coacd"
    path = folder / f"{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return [z[f"p{i}"] for i in range(len(z.files))]
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(v, f), threshold=threshold, seed=0)
    pieces = [np.asarray(pv, np.float64) for pv, _ in parts]
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **{f"p{i}": p for i, p in enumerate(pieces)})
    tmp.replace(path)
    return pieces


def grasp_model_xml(pieces: list[Piece], grasp: np.ndarray, hand: HandCfg, cfg: PhysicsCfg) -> str:
    """MJCF text of table + object + hand at ``grasp [4, 4]`` (world <- hand), fingers open (module docstring)."""
    total = sum(p.volume() for p in pieces)
    density = cfg.object_mass / max(total, 1e-12)
    assets, geoms = [], []
    for i, p in enumerate(pieces):
        common = f'name="obj_{i}" density="{density:.9g}" friction="{cfg.friction} 0.005 0.0001" condim="4"'
        if p.kind == "mesh":
            v = (np.asarray(p.vertices, np.float64) @ p.pose[:3, :3].T) + p.pose[:3, 3]
            assets.append(f'<mesh name="mesh_{i}" vertex="{_fmt(v)}"/>')
            geoms.append(f'<geom type="mesh" mesh="mesh_{i}" {common}/>')
        elif p.kind in _PRIMITIVES:
            geoms.append(f'<geom type="{p.kind}" size="{_fmt(p.size)}" pos="{_fmt(p.pose[:3, 3])}" '
                         f'quat="{_fmt(_quat(p.pose[:3, :3]))}" {common}/>')
        else:
            raise ValueError(f"unknown piece kind {p.kind!r}")
    lo = np.min([p.pose[:3, 3] for p in pieces], 0) if pieces else np.zeros(3)
    hd, fw, hh = hand.hand_depth, hand.finger_width, hand.hand_height
    ap = hand.aperture
    pd, pw, ph = max(hand.palm_depth, 1e-3), max(hand.palm_width, 1e-3), max(hand.palm_height, 1e-3)
    yf = ap / 2 + fw / 2
    fm = 0.1 * cfg.hand_mass
    g = np.asarray(grasp, np.float64)
    pos, quat = _fmt(g[:3, 3]), _fmt(_quat(g[:3, :3]))
    fr = f'friction="{cfg.friction} 0.005 0.0001" condim="4"'
    th = cfg.table_half_size
    finger = ('<body name="finger_{s}" gravcomp="1"><joint name="slide_{s}" type="slide" axis="0 {a} 0" '
              'range="0 {r:.9g}" damping="5"/><geom name="finger_{s}" type="box" size="{hx:.9g} {hy:.9g} {hz:.9g}" '
              'pos="{hx:.9g} {y:.9g} 0" mass="{m:.9g}" {fr}/></body>')
    return f"""<mujoco model="grasp_check">
  <compiler angle="radian"/>
  <option timestep="{cfg.timestep}" cone="elliptic" impratio="10" noslip_iterations="10"/>
  <asset>{''.join(assets)}</asset>
  <worldbody>
    <geom name="table" type="box" size="{th + 1.0:.9g} {th + 1.0:.9g} 0.02"
          pos="{lo[0]:.9g} {lo[1]:.9g} {cfg.table_height - 0.02:.9g}" {fr}/>
    <body name="object"><freejoint name="object_free"/>{''.join(geoms)}</body>
    <body name="target" mocap="true" pos="{pos}" quat="{quat}"/>
    <body name="hand" pos="{pos}" quat="{quat}" gravcomp="1"><freejoint name="hand_free"/>
      <geom name="palm" type="box" size="{pd / 2:.9g} {pw / 2:.9g} {ph / 2:.9g}" pos="{-pd / 2:.9g} 0 0"
            mass="{cfg.hand_mass}" {fr}/>
      {finger.format(s="left", a=1, r=ap / 2, hx=hd / 2, hy=fw / 2, hz=hh / 2, y=-yf, m=fm, fr=fr)}
      {finger.format(s="right", a=-1, r=ap / 2, hx=hd / 2, hy=fw / 2, hz=hh / 2, y=yf, m=fm, fr=fr)}
    </body>
  </worldbody>
  <contact><exclude body1="finger_left" body2="finger_right"/></contact>
  <equality><weld body1="target" body2="hand" solref="0.005 1"/></equality>
  <actuator>
    <position name="close_left" joint="slide_left" kp="{cfg.finger_kp}" ctrlrange="0 {ap / 2:.9g}"
              forcerange="{-cfg.finger_force} {cfg.finger_force}"/>
    <position name="close_right" joint="slide_right" kp="{cfg.finger_kp}" ctrlrange="0 {ap / 2:.9g}"
              forcerange="{-cfg.finger_force} {cfg.finger_force}"/>
  </actuator>
</mujoco>"""


def simulate_grasp(pieces: list[Piece], grasp, part: int, hand: HandCfg | None = None,
                   cfg: PhysicsCfg = PhysicsCfg()) -> PhysicsResult:
    """Close the hand at ``grasp`` on the object made of ``pieces``, lift it and check the result.

    Args:
        pieces: the object's collision pieces (world frame, resting on the table), e.g. :func:`pieces_from_mesh`.
        grasp: ``[4, 4]`` world <- hand pose (:mod:`bishtorch.grasp.hand` convention; numpy or torch).
        part: the requested part label.
        hand: hand geometry (default: the robot's gripper, :meth:`HandCfg.from_gripper`).
        cfg: settings.

    Returns:
        :class:`PhysicsResult` (never raises for a model that does not compile: :data:`COMPILE_FAILED`).
    """
    hand = hand or HandCfg.from_gripper()
    grasp = np.asarray(grasp.detach().cpu() if hasattr(grasp, "detach") else grasp, np.float64)
    secs: dict = {}
    t0 = time.perf_counter()
    try:
        import mujoco

        xml = grasp_model_xml(pieces, grasp, hand, cfg)
        m = mujoco.MjModel.from_xml_string(xml)
    except (ValueError, RuntimeError, TypeError, IndexError, ImportError) as e:  # mujoco: ValueError
        return PhysicsResult(COMPILE_FAILED, f"{type(e).__name__}: {e}".strip(), seconds={"compile": 0.0})
    d = mujoco.MjData(m)
    secs["compile"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    fingers = {gid("finger_left"), gid("finger_right")}
    hand_geoms = fingers | {gid("palm")}
    label_of = {gid(f"obj_{i}"): p.label for i, p in enumerate(pieces)}
    table = gid("table")
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")

    def finger_contacts() -> list[int]:
        """Part labels of the object geoms touching a finger (one entry per contact)."""
        out = []
        for c in d.contact[:d.ncon]:
            a, b = int(c.geom1), int(c.geom2)
            if a in fingers and b in label_of:
                out.append(label_of[b])
            elif b in fingers and a in label_of:
                out.append(label_of[a])
        return out

    mujoco.mj_forward(m, d)
    for c in d.contact[:d.ncon]:
        a, b = int(c.geom1), int(c.geom2)
        if (a in hand_geoms) != (b in hand_geoms) and (a in label_of or b in label_of or table in (a, b)) \
                and -float(c.dist) > cfg.max_start_penetration:
            what = "the table" if table in (a, b) else f"part {label_of.get(a, label_of.get(b))}"
            secs["simulate"] = time.perf_counter() - t0
            return PhysicsResult(HAND_COLLISION, f"the hand is {-float(c.dist) * 1e3:.1f} mm inside {what}",
                                 seconds=secs)
    z0 = float(d.xipos[obj][2])
    start = d.mocap_pos[0].copy()
    steps = 0

    def run(seconds: float, lift_from: float | None = None) -> None:
        nonlocal steps
        n = max(1, round(seconds / cfg.timestep))
        for k in range(n):
            if lift_from is not None:
                d.mocap_pos[0] = start + np.array([0.0, 0.0, lift_from + cfg.lift * (k + 1) / n])
            mujoco.mj_step(m, d)
        steps += n

    run(cfg.settle_time)
    d.ctrl[:] = hand.aperture / 2  # close both fingers (force-limited)
    run(cfg.close_time)
    after_close = finger_contacts()
    run(cfg.lift_time, lift_from=0.0)
    run(cfg.hold_time)
    secs["simulate"] = time.perf_counter() - t0
    if not np.isfinite(d.qpos).all():
        return PhysicsResult(SIM_UNSTABLE, "the state is not finite", steps=steps, seconds=secs)
    rise = float(d.xipos[obj][2]) - z0
    touched = tuple(sorted(set(finger_contacts())))
    res = PhysicsResult(SUCCESS, "", rise, touched, len(after_close), steps, secs)
    if not after_close:
        res.cause, res.message = NO_CONTACT, "no finger touches the object after closing"
    elif rise < cfg.min_lift_fraction * cfg.lift:
        res.cause = NOT_LIFTED
        res.message = f"the object rose {rise * 100:.1f} cm of the hand's {cfg.lift * 100:.1f} cm"
    elif part not in touched:
        res.cause = PART_NOT_TOUCHED
        res.message = f"lifted, but the fingers touch part(s) {list(touched)}, not part {part}"
    else:
        res.message = f"lifted {rise * 100:.1f} cm holding part {part}"
    return res

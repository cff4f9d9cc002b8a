"""Procedural part-labelled household objects (jug, cup, hammer, four-legged toy animal).

The paper's real-scan dataset (34 objects, 4 categories) cannot be shipped, so the default dataset is
generated: every object is a set of closed part meshes (lathes, lofts and swept tubes) concatenated into
one :class:`~bishtorch.structures.LabeledMesh` with one label per face.

Canonical frame (metres): z up, the object rests on ``z = 0`` (min z is exactly 0) and its x-y bounding
box is centred on the origin. Orientation per category:

- ``cup`` / ``jug``: body axis along z, handle towards +x (in the x-z plane).
- ``hammer``: lying on its side, handle along x, head at +x with its long axis along y; the hammer is
  tilted about y by the few degrees that make it rest on the head and the butt of the handle.
- ``fourleg``: standing on its four legs, head towards +x.

Shapes vary with the seed (proportions, lathe profiles, handle loop shape and cross-section, cap type,
head type, leg thickness/length, neck/head size); the same seed gives identical bytes.
"""

import zlib
from math import comb
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import PchipInterpolator

from bishtorch.structures import LabeledMesh

if TYPE_CHECKING:
    import trimesh

CATEGORIES: dict[str, tuple[str, ...]] = {
    "jug": ("body", "handle", "cap"),
    "cup": ("body", "handle"),
    "hammer": ("handle", "head"),
    "fourleg": ("torso", "legs", "head"),
}

# Composition of the paper's real dataset (34 objects).
RD_PROPORTIONS: dict[str, int] = {"jug": 10, "hammer": 7, "fourleg": 8, "cup": 9}

_MIN_FACE_AREA = 1e-12  # m^2; faces below this are dropped as degenerate

# ----------------------------------------------------------------------------------------------------
# Geometry primitives
# ----------------------------------------------------------------------------------------------------


def _loft(rings: np.ndarray, start: np.ndarray | None = None,
          end: np.ndarray | None = None) -> "trimesh.Trimesh":
    """Closed mesh through a sequence of rings, capped by fans.

    Args:
        rings: ``[S, n, 3]`` ring vertices; ring ``i`` is joined to ring ``i + 1``.
        start: apex of the first cap (``None``: centroid of the first ring, i.e. a flat cap).
        end: apex of the last cap (``None``: centroid of the last ring).

    Returns:
        A watertight mesh with outward normals.
    """
    S, n, _ = rings.shape
    start = rings[0].mean(0) if start is None else np.asarray(start, float)
    end = rings[-1].mean(0) if end is None else np.asarray(end, float)
    verts = np.concatenate([rings.reshape(-1, 3), start[None], end[None]])
    i = np.arange(S - 1)[:, None]
    j = np.arange(n)[None, :]
    j1 = (j + 1) % n
    a, b, c, d = i * n + j, i * n + j1, (i + 1) * n + j1, (i + 1) * n + j
    side = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    jj, jj1 = np.arange(n), (np.arange(n) + 1) % n
    cap0 = np.stack([np.full(n, S * n), jj1, jj], -1)
    cap1 = np.stack([np.full(n, S * n + 1), (S - 1) * n + jj, (S - 1) * n + jj1], -1)
    faces = np.concatenate([side, cap0, cap1]).astype(np.int64)
    import trimesh  # only where meshes are built (the core imports without it)

    mesh = trimesh.Trimesh(verts, faces, process=False)
    trimesh.repair.fix_normals(mesh)
    return mesh


def _lathe(profile: np.ndarray, n_seg: int) -> "trimesh.Trimesh":
    """Revolve an ``(r, z)`` profile about the z axis; first and last points must lie on the axis."""
    r, z = profile[1:-1, 0], profile[1:-1, 1]
    t = 2 * np.pi * np.arange(n_seg) / n_seg
    zz = np.broadcast_to(z[:, None], (len(z), n_seg))
    rings = np.stack([r[:, None] * np.cos(t), r[:, None] * np.sin(t), zz], -1)
    return _loft(rings, [0.0, 0.0, profile[0, 1]], [0.0, 0.0, profile[-1, 1]])


def _superellipse(n: int, a: float, b: float, p: float = 2.0) -> np.ndarray:
    """``[n, 2]`` points of the superellipse ``|x/a|^p + |y/b|^p = 1`` (counter-clockwise)."""
    t = 2 * np.pi * np.arange(n) / n
    c, s = np.cos(t), np.sin(t)
    return np.stack([a * np.sign(c) * np.abs(c) ** (2 / p), b * np.sign(s) * np.abs(s) ** (2 / p)], -1)


def _resample(path: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline to ``n`` points equally spaced in arc length."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    path = path[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, path[:, k]) for k in range(path.shape[1])], -1)


def _bezier(ctrl: np.ndarray, n: int) -> np.ndarray:
    """Dense Bezier curve through the ``[k, d]`` control points, resampled to ``n`` points."""
    ctrl = np.asarray(ctrl, float)
    k = len(ctrl) - 1
    t = np.linspace(0.0, 1.0, 8 * n)[:, None]
    basis = np.concatenate([comb(k, i) * t**i * (1 - t) ** (k - i) for i in range(k + 1)], 1)
    return _resample(basis @ ctrl, n)


def _sweep(path: np.ndarray, section: np.ndarray, scale: np.ndarray | None = None, ref=(0.0, 1.0, 0.0),
           start: np.ndarray | None = None, end: np.ndarray | None = None) -> "trimesh.Trimesh":
    """Sweep a 2-D cross-section along a 3-D path (projection-transported frames).

    Args:
        path: ``[P, 3]`` path points.
        section: ``[n, 2]`` cross-section in the (normal, binormal) frame; the normal starts as ``ref``
            projected orthogonally to the first tangent.
        scale: ``[P]`` or ``[P, 2]`` per-point scale of the section (default 1).
        ref: reference direction of the first normal.
        start, end: cap apexes as in :func:`_loft`.
    """
    P = len(path)
    T = np.gradient(path, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    ref = np.asarray(ref, float)
    N = np.empty_like(path)
    v = ref - ref.dot(T[0]) * T[0]
    if np.linalg.norm(v) < 1e-6:
        v = np.cross(T[0], [1.0, 0.0, 0.0] if abs(T[0, 0]) < 0.9 else [0.0, 1.0, 0.0])
    N[0] = v / np.linalg.norm(v)
    for i in range(1, P):
        v = N[i - 1] - N[i - 1].dot(T[i]) * T[i]
        N[i] = v / np.linalg.norm(v)
    B = np.cross(T, N)
    sc = np.ones((P, 2)) if scale is None else np.asarray(scale, float).reshape(P, -1)
    sc = np.broadcast_to(sc, (P, 2))
    u = section[None, :, 0] * sc[:, 0:1]
    w = section[None, :, 1] * sc[:, 1:2]
    rings = path[:, None, :] + u[..., None] * N[:, None, :] + w[..., None] * B[:, None, :]
    return _loft(rings, start, end)


def _segments_profile(segments: list[np.ndarray], min_gap: float = 5e-4) -> np.ndarray:
    """Concatenate profile segments, dropping points closer than ``min_gap`` to the previous kept one.

    The end points (on the axis for lathes) are always kept.
    """
    pts = np.concatenate(segments)
    keep = [0]
    for i in range(1, len(pts) - 1):
        if np.linalg.norm(pts[i] - pts[keep[-1]]) > min_gap and np.linalg.norm(pts[i] - pts[-1]) > min_gap:
            keep.append(i)
    keep.append(len(pts) - 1)
    return pts[keep]


def _arc(center, radius: float, a0: float, a1: float, ds: float) -> np.ndarray:
    n = max(2, int(np.ceil(abs(a1 - a0) * radius / ds)) + 1)
    t = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)], -1)


def _line(p0, p1, ds: float) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / ds)) + 1)
    return p0 + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)


def _curve_rz(r_of_z, z0: float, z1: float, ds: float) -> np.ndarray:
    """Profile points ``(r(z), z)`` for z from ``z0`` to ``z1`` spaced about ``ds`` in arc length."""
    zz = np.linspace(z0, z1, 400)
    pts = np.stack([r_of_z(zz), zz], -1)
    length = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    return _resample(pts, max(2, int(np.ceil(length / ds)) + 1))


# ----------------------------------------------------------------------------------------------------
# Shared part: loop handle on a body of revolution
# ----------------------------------------------------------------------------------------------------


def _loop_handle(rng: np.random.Generator, r_of_z, z_top: float, z_bot: float, ht: float, hw: float,
                 gap: float, ov_base: float, ov_max: float = np.inf, n_path: int = 44,
                 n_sec: int = 16) -> "trimesh.Trimesh":
    """A bent tube in the x-z plane (y = 0) attached to a body of revolution on its +x side.

    The centre line is a superellipse half-loop (exponent 2: round "C", larger: "D") with horizontal
    stubs into the body surface, so both ends enter the body horizontally and barely overlap it.

    Args:
        r_of_z: body outer radius as a function of z (vectorised).
        z_top, z_bot: attachment heights.
        ht, hw: half thickness (in the loop plane) and half width (along y) of the tube section.
        gap: horizontal clearance at mid height between the body and the inner side of the tube.
        ov_base: how deep the tube ends go into the body beyond its surface.
        ov_max: cap on that depth (e.g. wall thickness of a hollow cup).
    """
    p = rng.uniform(2.0, 3.2)
    skew = rng.uniform(-0.2, 0.2)
    p_sec = rng.uniform(2.0, 3.0)
    zs = np.linspace(z_bot, z_top, 64)
    rmax = float(np.max(r_of_z(zs)))
    zm, rz = 0.5 * (z_top + z_bot), 0.5 * (z_top - z_bot)
    xc = max(float(r_of_z(z_top)), float(r_of_z(z_bot)))
    a = rmax - xc + gap + ht
    th = np.linspace(np.pi / 2, -np.pi / 2, 200)
    c, s = np.cos(th), np.sin(th)
    reach = a * (1 + skew * s)
    arc = np.stack([xc + reach * np.abs(c) ** (2 / p), zm + rz * np.sign(s) * np.abs(s) ** (2 / p)], -1)

    def depth(z):
        # Deep enough for the flat end cap (half width hw on a curved surface, half height ht on a slope).
        r0 = float(r_of_z(z))
        slope = r0 - min(float(r_of_z(z - ht)), float(r_of_z(z + ht)))
        return min(ov_base + hw**2 / (2 * r0) + max(slope, 0.0), ov_max)

    p0 = [float(r_of_z(z_top)) - depth(z_top), z_top]
    p1 = [float(r_of_z(z_bot)) - depth(z_bot), z_bot]
    path2 = np.concatenate([_line(p0, arc[0], 1e-3), arc, _line(arc[-1], p1, 1e-3)])
    path2 = _resample(path2, n_path)
    path = np.stack([path2[:, 0], np.zeros(n_path), path2[:, 1]], -1)
    return _sweep(path, _superellipse(n_sec, hw, ht, p_sec), ref=(0.0, 1.0, 0.0))


# ----------------------------------------------------------------------------------------------------
# Categories (built at about the right size; _finish rescales to an exact sampled size)
# ----------------------------------------------------------------------------------------------------


def _cup(rng: np.random.Generator):
    H = rng.uniform(0.085, 0.105)
    R0 = rng.uniform(0.030, 0.040)
    R1 = R0 * rng.uniform(1.0, 1.3)
    bulge = rng.uniform(-0.03, 0.08) * R0
    gam = rng.uniform(0.7, 1.5)
    t = rng.uniform(0.0035, 0.005)
    tb = rng.uniform(0.005, 0.009)
    f = rng.uniform(0.003, 0.008)
    fi = 0.6 * f
    ds = 0.005

    def r_out(z):
        z = np.clip(z, 0.0, H)
        return R0 + (R1 - R0) * (z / H) ** gam + bulge * np.sin(np.pi * z / H)

    prof = _segments_profile([
        _line([0.0, 0.0], [float(r_out(0.0)) - f, 0.0], ds),
        _arc([float(r_out(0.0)) - f, f], f, -np.pi / 2, 0.0, 0.4 * ds),
        _curve_rz(r_out, f, H, ds),
        _arc([float(r_out(H)) - t / 2, H], t / 2, 0.0, np.pi, 0.4 * ds),
        _curve_rz(lambda z: r_out(z) - t, H, tb + fi, ds),
        _arc([float(r_out(tb + fi)) - t - fi, tb + fi], fi, 0.0, -np.pi / 2, 0.4 * ds),
        _line([float(r_out(tb + fi)) - t - fi, tb], [0.0, tb], ds),
    ])
    body = _lathe(prof, 40)
    z_top = H * rng.uniform(0.72, 0.86)
    z_bot = H * rng.uniform(0.2, 0.34)
    ht = rng.uniform(0.0035, 0.005)
    hw = min(ht * rng.uniform(1.0, 1.7), 0.007)
    handle = _loop_handle(rng, r_out, z_top, z_bot, ht, hw, gap=rng.uniform(0.018, 0.026),
                          ov_base=0.0005, ov_max=t - 0.001)
    return [(body, 0), (handle, 1)], ("z", rng.uniform(0.08, 0.11))


def _jug(rng: np.random.Generator):
    hc = rng.uniform(0.02, 0.035)  # cap height
    Hb = rng.uniform(0.17, 0.22)  # body height
    R0 = rng.uniform(0.045, 0.062)
    Rb = R0 * rng.uniform(1.0, 1.2)
    Rn = rng.uniform(0.022, 0.032)
    zb = Hb * rng.uniform(0.3, 0.5)
    zs = Hb * rng.uniform(0.62, 0.75)
    zn = Hb * rng.uniform(0.82, 0.9)
    Rs = Rn + (Rb - Rn) * rng.uniform(0.45, 0.8)
    f = rng.uniform(0.004, 0.01)
    ds = 0.0075
    spline = PchipInterpolator([0.0, zb, zs, zn, Hb], [R0, Rb, Rs, Rn, Rn])

    def r_out(z):
        return spline(np.clip(z, 0.0, Hb))

    prof = _segments_profile([
        _line([0.0, 0.0], [R0 - f, 0.0], ds),
        _arc([R0 - f, f], f, -np.pi / 2, 0.0, 0.4 * ds),
        _curve_rz(r_out, f, Hb, ds),
        _line([Rn, Hb], [0.0, Hb], ds),
    ])
    body = _lathe(prof, 44)

    # Cap: sits over the top of the neck.
    Rc = Rn + rng.uniform(0.002, 0.005)
    z0, z1 = Hb - 0.35 * hc, Hb + 0.65 * hc
    kind = rng.integers(3)
    e = min(0.004, 0.3 * hc)
    if kind == 0:  # screw cap: flat top, rounded edge
        segs = [_line([0.0, z0], [Rc, z0], ds), _line([Rc, z0], [Rc, z1 - e], ds),
                _arc([Rc - e, z1 - e], e, 0.0, np.pi / 2, 0.002), _line([Rc - e, z1], [0.0, z1], ds)]
    elif kind == 1:  # dome lid
        zd = z0 + 0.45 * hc
        dome = _arc([0.0, 0.0], 1.0, 0.0, np.pi / 2, 0.05)
        segs = [_line([0.0, z0], [Rc, z0], ds), _line([Rc, z0], [Rc, zd], ds),
                np.stack([Rc * dome[:, 0], zd + (z1 - zd) * dome[:, 1]], -1)]
    else:  # flat lid with a knob
        rk = Rc * rng.uniform(0.3, 0.45)
        zl = z0 + 0.55 * hc
        zk = z1 - 0.4 * rk
        knob = _arc([0.0, 0.0], rk, 0.0, np.pi / 2, 0.002) * [1.0, 0.4] + [0.0, zk]  # flattened dome
        segs = [_line([0.0, z0], [Rc, z0], ds), _line([Rc, z0], [Rc, zl], ds), _line([Rc, zl], [rk, zl], ds),
                _line([rk, zl], [rk, zk], ds), knob]
    cap = _lathe(_segments_profile(segs), 40)

    z_top = Hb * rng.uniform(0.6, 0.78)
    z_bot = Hb * rng.uniform(0.2, 0.36)
    ht = rng.uniform(0.005, 0.0075)
    hw = ht * rng.uniform(1.0, 1.6)
    handle = _loop_handle(rng, r_out, z_top, z_bot, ht, hw, gap=rng.uniform(0.028, 0.04), ov_base=0.003,
                          n_path=48, n_sec=16)
    return [(body, 0), (handle, 1), (cap, 2)], ("z", rng.uniform(0.18, 0.26))


def _hammer(rng: np.random.Generator):
    L = rng.uniform(0.26, 0.34)
    kind = int(rng.integers(3))  # 0 claw, 1 ball peen, 2 mallet/sledge
    Lh = rng.uniform(0.09, 0.13) if kind < 2 else rng.uniform(0.08, 0.12)
    hx = rng.uniform(0.011, 0.016) if kind < 2 else rng.uniform(0.016, 0.022)
    rg = rng.uniform(0.010, 0.0135)
    hz = max(rng.uniform(0.011, 0.017), 1.2 * rg) if kind < 2 else hx
    p = rng.uniform(2.0, 2.4) if kind == 2 else rng.uniform(2.0, 5.0)
    x_head = L - hx

    # Head: loft along y of superellipse sections in (x, z).
    S = 36
    lin = np.linspace(0.0, 1.0, S)
    v = -0.5 * (np.cos(np.pi * lin) + 1 - 2 * lin)  # somewhat denser at the ends
    sx = np.ones(S)
    sz = np.ones(S)
    cx = np.zeros(S)
    end0 = None
    neck = 1 - rng.uniform(0.1, 0.25) * np.exp(-(((v - 0.2) / 0.25) ** 2))
    if kind == 0:  # claw at -y: thinner and curving back towards the handle
        w = np.clip(-v, 0.0, 1.0)
        sx = np.where(v < 0, 1 - 0.6 * w**1.2, neck)
        sz = np.where(v < 0, 1 - 0.3 * w, neck)
        cx = -1.1 * hx * w**2
    elif kind == 1:  # ball peen at -y
        v = np.linspace(-0.97, 1.0, S)
        w = np.clip((-v - 0.45) / 0.55, 0.0, 1.0)
        ball = np.sqrt(np.clip(1 - w**2, 0.0, 1.0))
        waist = 1 - 0.3 * np.exp(-(((v + 0.3) / 0.2) ** 2))
        sx = np.where(v < -0.45, 0.85 * ball, np.where(v < 0, waist, 1.0))
        sz = sx.copy()
        end0 = np.array([x_head, -0.5 * Lh, 0.0])
    face = np.clip((np.abs(v) - 0.9) / 0.1, 0.0, 1.0)  # chamfer of the striking face(s)
    chamfer = 1 - 0.12 * face * ((v > 0) | (kind == 2))
    sx, sz = sx * chamfer, sz * chamfer
    sec = _superellipse(32, hx, hz, p)
    y = 0.5 * Lh * v
    rings = np.stack([x_head + cx[:, None] + sx[:, None] * sec[None, :, 0],
                      np.broadcast_to(y[:, None], (S, 32)), sz[:, None] * sec[None, :, 1]], -1)
    head = _loft(rings, start=end0)

    # Handle: loft along x, oval section elongated along y (the swing direction).
    rn = rg * rng.uniform(0.62, 0.85)
    ar = rng.uniform(1.1, 1.4)
    x_end = x_head - 0.4 * hx
    prof = PchipInterpolator([0.0, 0.04, 0.3, 0.8, 1.0], [0.9 * rg, 1.06 * rg, rg, rn, 1.1 * rn])
    n_h = 40
    u = np.linspace(0.0, 1.0, n_h)
    rad = prof(u)
    sec = _superellipse(24, ar, 1.0, rng.uniform(2.0, 2.6))
    rings = np.stack([np.broadcast_to((u * x_end)[:, None], (n_h, 24)), rad[:, None] * sec[None, :, 0],
                      rad[:, None] * sec[None, :, 1]], -1)
    handle = _loft(rings)
    return [(handle, 0), (head, 1)], ("x", rng.uniform(0.25, 0.35))


def _fourleg(rng: np.random.Generator):
    a = rng.uniform(0.045, 0.07)  # torso half length
    b = rng.uniform(0.025, 0.036)  # half width
    c = b * rng.uniform(0.95, 1.3)  # half height
    q = rng.uniform(2.0, 3.0)  # along-length superellipse exponent (boxier torso)
    pc = rng.uniform(2.0, 2.5)  # cross-section exponent
    chest = rng.uniform(0.0, 0.15)
    back = rng.uniform(-0.004, 0.008)
    Ll = rng.uniform(0.03, 0.06)  # visible leg length under the torso centre
    zt = Ll + c

    def f(u):
        return (1 - np.abs(u) ** q) ** (1 / q)

    def torso_dims(x):
        u = np.clip(x / a, -1.0, 1.0)
        s = f(u) * (1 + chest * u)
        return b * s, c * s, zt + back * u

    # Torso: loft along x.
    S, n = 30, 36
    u = -np.cos(np.linspace(0.0, np.pi, S + 2))[1:-1]
    ry, rz, zc = torso_dims(a * u)
    sec = _superellipse(n, 1.0, 1.0, pc)
    rings = np.stack([np.broadcast_to((a * u)[:, None], (S, n)), ry[:, None] * sec[None, :, 0],
                      zc[:, None] + rz[:, None] * sec[None, :, 1]], -1)
    torso = _loft(rings, [-a, 0.0, zt - back], [a, 0.0, zt + back])
    parts = [(torso, 0)]

    def bottom_z(x, y):
        ry, rz, zc = torso_dims(x)
        return zc - rz * np.clip(1 - np.abs(y / ry) ** pc, 0.0, 1.0) ** (1 / pc)

    # Legs.
    r1 = rng.uniform(0.0065, 0.011)
    r2 = r1 * rng.uniform(0.6, 0.9)
    xf, xb = a * rng.uniform(0.5, 0.68), a * rng.uniform(0.5, 0.68)
    splay = rng.uniform(0.0, 0.008)
    knee = rng.uniform(-0.006, 0.006)
    circ = _superellipse(14, 1.0, 1.0, 2.0)
    tt = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    for x0 in (xf, -xb):
        ry0 = torso_dims(x0)[0]
        y0 = min(0.55 * b, 0.85 * ry0 - r1)
        for sy in (1.0, -1.0):
            yl = sy * y0
            ztop = float(np.max(bottom_z(x0 + r1 * np.cos(tt), yl + r1 * np.sin(tt)))) + 0.003
            path = _bezier([[x0, yl, ztop], [x0 + knee, yl + sy * splay, 0.45 * ztop],
                            [x0 + knee, yl + sy * splay, 0.0]], 14)
            s = np.linspace(r1, r2, 14)
            parts.append((_sweep(path, circ, s, ref=(1.0, 0.0, 0.0)), 1))

    # Neck and head.
    ah = rng.uniform(0.018, 0.028)  # head half length (back part)
    bh = rng.uniform(0.012, 0.018)
    ch = bh * rng.uniform(0.9, 1.2)
    snout = rng.uniform(0.0, 0.6)
    phi = np.deg2rad(rng.uniform(20.0, 50.0))
    lvis = rng.uniform(0.003, 0.02)
    rneck = ch * rng.uniform(0.6, 0.8)
    x0 = 0.7 * a
    ry0, rz0, zc0 = torso_dims(x0)
    p0 = np.array([x0, 0.0, zc0 + 0.5 * rz0])
    dirn = np.array([np.cos(phi), 0.0, np.sin(phi)])
    hc = p0 + (0.8 * rz0 + lvis + 0.6 * ah) * dirn + np.array([0.5 * ah, 0.0, 0.0])
    p1 = hc - np.array([0.4 * ah, 0.0, 0.0])
    path = _bezier([p0, p0 + 0.6 * np.linalg.norm(p1 - p0) * dirn, p1], 12)
    parts.append((_sweep(path, _superellipse(16, 1.0, 1.0, 2.0), np.linspace(1.2 * rneck, rneck, 12),
                         ref=(0.0, 1.0, 0.0)), 2))
    Sh, nh = 22, 28
    uh = -np.cos(np.linspace(0.0, np.pi, Sh + 2))[1:-1]
    xh = np.where(uh < 0, ah * uh, ah * (1 + snout) * uh)
    taper = 1 - 0.35 * snout * np.clip(uh, 0.0, 1.0)
    sh = np.sqrt(1 - uh**2) * taper
    drop = -0.25 * ch * snout * np.clip(uh, 0.0, 1.0) ** 2
    sec = _superellipse(nh, bh, ch, 2.0)
    rings = np.stack([np.broadcast_to((hc[0] + xh)[:, None], (Sh, nh)), sh[:, None] * sec[None, :, 0],
                      hc[2] + drop[:, None] + sh[:, None] * sec[None, :, 1]], -1)
    head = _loft(rings, hc - [ah, 0.0, 0.0], hc + [ah * (1 + snout), 0.0, drop[-1]])
    parts.append((head, 2))
    # Ears: small cones on top of the head.
    el = rng.uniform(0.006, 0.016)
    re = rng.uniform(0.003, 0.0055)
    for sy in (1.0, -1.0):
        base = hc + np.array([-0.3 * ah, sy * 0.5 * bh, 0.55 * ch])
        tip = base + np.array([-0.25 * el, sy * 0.35 * el, 0.4 * ch + el])
        path = base + np.linspace(0.0, 0.9, 6)[:, None] * (tip - base)
        parts.append((_sweep(path, _superellipse(10, 1.0, 1.0, 2.0), re * np.linspace(1.0, 0.25, 6),
                             ref=(1.0, 0.0, 0.0), end=tip), 2))
    # Optional tail (labelled torso).
    if rng.uniform() < 0.6:
        tl = rng.uniform(0.025, 0.06)
        rt = rng.uniform(0.0025, 0.0045)
        lift = rng.uniform(-0.5, 0.8)
        t0 = np.array([-0.85 * a, 0.0, zt - back + 0.2 * c])
        path = _bezier([t0, t0 + [-0.6 * tl, 0.0, 0.1 * tl], t0 + [-0.9 * tl, 0.0, lift * tl]], 14)
        tip = path[-1] + (path[-1] - path[-2])
        parts.append((_sweep(path, _superellipse(10, 1.0, 1.0, 2.0), rt * np.linspace(1.0, 0.45, 14),
                             ref=(0.0, 1.0, 0.0), end=tip), 0))
    return parts, ("x", rng.uniform(0.15, 0.25))


_BUILDERS = {"jug": _jug, "cup": _cup, "hammer": _hammer, "fourleg": _fourleg}


# ----------------------------------------------------------------------------------------------------
# Assembly
# ----------------------------------------------------------------------------------------------------


def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _rest_tilt(vertices: np.ndarray, centre_x: float) -> np.ndarray:
    """Rotate about y so the object rests on the lower x-z hull edge below ``centre_x``."""
    pts = np.unique(np.round(vertices[:, [0, 2]], 12), axis=0)  # sorted by x then z
    hull: list[np.ndarray] = []
    for p in pts:  # lower hull, monotone chain
        while len(hull) >= 2 and _cross2(hull[-1] - hull[-2], p - hull[-2]) <= 0:
            hull.pop()
        hull.append(p)
    hull_arr = np.array(hull)
    k = int(np.clip(np.searchsorted(hull_arr[:, 0], centre_x) - 1, 0, len(hull_arr) - 2))
    d = hull_arr[k + 1] - hull_arr[k]
    ang = np.arctan2(d[1], d[0])  # rotate by -ang about y (x-z plane)
    ca, sa = np.cos(ang), np.sin(ang)
    x, z = vertices[:, 0], vertices[:, 2]
    out = vertices.copy()
    out[:, 0] = ca * x + sa * z
    out[:, 2] = -sa * x + ca * z
    return out


def _stable_seed(*parts) -> int:
    """A 63-bit seed from ints and strings, stable across processes (no salted ``hash``)."""
    words = [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]
    return int(np.random.SeedSequence(words).generate_state(2, np.uint64)[0] >> np.uint64(1))


def make_object(category: str, seed: int, name: str | None = None) -> LabeledMesh:
    """Generate one part-labelled object in its canonical frame (metres).

    Args:
        category: one of :data:`CATEGORIES`.
        seed: shape seed; the same seed gives an identical mesh.
        name: object name (default ``"{category}_s{seed}"``).

    Returns:
        The mesh; each part is a separate closed, outward-oriented sub-mesh (vertices not shared
        between parts), labelled by its index in ``CATEGORIES[category]``.
    """
    if category not in _BUILDERS:
        raise ValueError(f"unknown category {category!r}; expected one of {sorted(_BUILDERS)}")
    rng = np.random.default_rng(_stable_seed(category, seed))
    parts, (axis, size) = _BUILDERS[category](rng)
    verts, faces, labels, off = [], [], [], 0
    for mesh, label in parts:
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        verts.append(v)
        faces.append(f + off)
        labels.append(np.full(len(f), label, np.int64))
        off += len(v)
    V, F, L = np.concatenate(verts), np.concatenate(faces), np.concatenate(labels)

    if category == "hammer":
        V = _rest_tilt(V, float(np.mean(V[:, 0])))
    k = {"x": 0, "y": 1, "z": 2}[axis]
    V = V * (size / float(np.ptp(V[:, k])))
    lo, hi = V.min(0), V.max(0)
    V = V - np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])

    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    ok = area > _MIN_FACE_AREA
    F, L = F[ok], L[ok]
    return LabeledMesh(
        name=name if name is not None else f"{category}_s{seed}",
        category=category,
        vertices=np.ascontiguousarray(V, np.float64),
        faces=np.ascontiguousarray(F, np.int64),
        face_labels=np.ascontiguousarray(L, np.int64),
        label_names=CATEGORIES[category],
        source=f"procedural:{category}:seed={seed}",
    )


def make_dataset(categories=None, per_category: int | dict[str, int] = 5, seed: int = 0) -> list[LabeledMesh]:
    """Generate a deterministic procedural dataset.

    Args:
        categories: category names (default: all of :data:`CATEGORIES`, in its order).
        per_category: objects per category, or a mapping category -> count (e.g. :data:`RD_PROPORTIONS`).
        seed: dataset seed; object ``i`` of category ``c`` uses a seed derived stably from
            ``(seed, c, i)``.

    Returns:
        Objects named ``"{category}_{i:04d}"``, grouped by category.
    """
    cats = list(CATEGORIES) if categories is None else list(categories)
    out = []
    for cat in cats:
        count = per_category[cat] if isinstance(per_category, dict) else int(per_category)
        for i in range(count):
            obj_seed = _stable_seed(int(seed), cat, i)
            out.append(make_object(cat, obj_seed, name=f"{cat}_{i:04d}"))
    return out

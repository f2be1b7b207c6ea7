"""Added mass of the towed vehicle by a boundary-element (panel) method (optional extra).

The paper computed the vehicle's added-mass matrix with a 3-D panel method; towjax's
default is strip theory (:meth:`towjax.vehicle.Vehicle.strip_theory_added_mass`,
docs/model.md: the towed vehicle). This module computes the 6x6 matrix with the Capytaine BEM
library (``pip install towjax[bem]``) in an **unbounded fluid** (no free surface, no
sea bottom: ``free_surface=inf``, ``water_depth=inf``, where the radiation problem
reduces to the Rankine 1/r Green function and the added mass is frequency-independent,
i.e. the zero- and infinite-frequency limits coincide), compares it with strip theory,
and caches it in a ``.npz`` file that a vehicle can use as its ``added_mass``
without Capytaine installed (:func:`load_added_mass`).

Geometry (:func:`mesh_vehicle`), a closed, watertight surface:

- hull: a circular cylinder of the vehicle's length and diameter with flat end caps,
  centred on the body origin, axis along x;
- fins: NACA 00xx sections (closed trailing edge) of chord ``c`` and maximum
  thickness ``thickness_ratio * c`` (section area 0.685 t c^2, as in the vehicle's
  displaced volume), extruded over the span with a flat tip; chord centred on
  ``Fin.position[0]`` (shifted, with a warning, to stay within the hull when it
  would overhang an end). Horizontal fins span ``y`` from ``position[1] - span/2``
  to ``position[1] + span/2`` in the plane ``z = position[2]``; a vertical fin sits
  on top of the hull (below it if ``position[2] > 0``) in the plane
  ``y = position[1]`` and spans ``span`` from the hull surface: its root is at the
  hull top whatever its hydrodynamic reference point ``position[2]`` is. (A box
  section of the same thickness would add about 15 % to a fin's normal added mass:
  a 2-D rectangle of t/c = 0.12 has 1.15 times the flat plate's, an ellipse or an
  airfoil about 1.0 times.)
- union: the fins are **clipped to the hull**. Each root section lies on the
  cylinder, the hull grid is built through the fins' root nodes (two moving lines
  per root band, which meet where the band has no fin), and the hull panels inside
  each root footprint are removed, so the surface is the closed, consistently
  oriented boundary of the union (every edge shared by two panels). A horizontal
  fin through the hull becomes two half-wings (exposed span about ``span - D``); a
  fin clear of the hull gets a root cap. Fins sharing a root band (the main and
  tail wings) must not overlap along x; different bands must not overlap around
  the hull. Panels are flat (Capytaine's); curved fin surfaces make some of them
  slightly non-planar.

Accuracy (the paper vehicle, sea water): the heave term is 1445, 1432, 1416 and
1408 kg at resolution 12, 16, 24 and 32 (1226, 2105, 4770 and 8370 panels; about 2,
3, 12 and 36 s on 2 cores); a sphere and a prolate spheroid (L/D = 5) at resolution
24 are within 2 % of the exact values (low by about the flat panels' missing volume);
an isolated NACA 0012 rectangular wing of aspect ratio 3.3 gets 0.855 of the strip
value rho pi c^2 / 4 per span (a flat plate of that aspect ratio: about 0.84).
Tested with Capytaine 2.1, 2.2.1, 2.3.1 and 3.0.0.

Axes. towjax's body axes are x forward, y starboard, z down, origin at the hull
centre; Capytaine's are z up. The mesh is built in Capytaine's axes x forward,
y port, z up - towjax's axes turned by 180 deg about x, a proper rotation - so that
``(x, y, z)_capytaine = (x, -y, -z)_towjax``. The same diagonal
``T = diag(1, -1, -1)`` maps forces, moments, velocities and rates, so
``M_towjax = Tb M_capytaine Tb`` with ``Tb = diag(1, -1, -1, 1, -1, -1)``.
DOF order: surge, sway, heave, roll, pitch, yaw (rotations about the origin).
Units of the 6x6 matrix: kg (translation block), kg m (coupling), kg m^2 (rotation).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from towjax.presets import paper_vehicle
from towjax.vehicle import HORIZONTAL, Fin, Vehicle
from towjax.water import Water

#: Default mesh resolution: panels around the hull circumference (the target panel
#: edge is pi D / resolution on the hull and on the fins).
DEFAULT_RESOLUTION = 24
DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
_CPT_DOFS = ("Surge", "Sway", "Heave", "Roll", "Pitch", "Yaw")
#: towjax body axes <-> Capytaine axes (rotation by pi about x), per DOF.
_AXES_SIGN = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
_INSTALL_HINT = ("towjax.bem needs the Capytaine boundary-element library: "
                 "pip install 'towjax[bem]' (or pip install 'capytaine>=2.0')")


def _capytaine():
    """Import Capytaine, or raise an ImportError that says how to install it."""
    try:
        import capytaine
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL_HINT) from err
    return capytaine


@contextlib.contextmanager
def _quiet_capytaine():
    """Silence Capytaine's INFO/WARNING chatter (its "precomputing tabulation" notice
    is printed even when no tabulation is used) for the duration of a block."""
    logger = logging.getLogger("capytaine")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


# ---- mesh primitives (numpy, towjax body axes) ----------------------------------------
class _Surface:
    """A growing list of vertices (m) and quadrilateral faces (vertex indices);
    coincident vertices and degenerate faces are cleaned by Capytaine's ``Mesh``."""

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.faces: list[list[int]] = []
        self._n = 0

    def add(self, points: np.ndarray, faces: Sequence[Sequence[int]]) -> None:
        """Append points and faces (local indices); a triangle is stored as a quad with
        its last vertex repeated (the convention of every Capytaine version)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        self.vertices.append(points)
        self.faces.extend([[self._n + int(k) for k in (list(f) + [f[-1]])[:4]] for f in faces])
        self._n += len(points)

    def grid(self, grid: np.ndarray, outward, mask: np.ndarray | None = None) -> None:
        """Quadrilaterals of a structured (a, b, 3) grid of points (collapsed edges make
        triangles or vanish), oriented so that the normal of the largest kept panel
        points along ``outward`` (a 3-vector, or a function of the panel's centre giving
        one); ``mask`` (a-1, b-1) selects the panels kept."""
        a, b = grid.shape[:2]
        idx = np.arange(a * b).reshape(a, b)
        quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1)
        if mask is not None:
            quads = quads[mask]
        quads = quads.reshape(-1, 4)
        if len(quads) == 0:
            return
        pts = grid.reshape(-1, 3)
        q = pts[quads]
        normals = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
        k = int(np.argmax(np.linalg.norm(normals, axis=1)))
        if callable(outward):
            outward = outward(q[k].mean(axis=0))
        if np.dot(normals[k], outward) < 0.0:
            quads = quads[:, ::-1]
        # start each quad so that vertices 0-2 span its shorter diagonal: a non-planar
        # quad's centre then does not depend on the grid's direction (mirror-symmetric
        # bodies get mirror-symmetric panels)
        q = pts[quads]
        longer = (np.linalg.norm(q[:, 2] - q[:, 0], axis=1)
                  > np.linalg.norm(q[:, 3] - q[:, 1], axis=1) * (1.0 + 1e-9))
        quads[longer] = np.roll(quads[longer], -1, axis=1)
        self.add(pts, quads.tolist())

    def arrays(self) -> tuple[np.ndarray, list[list[int]]]:
        return np.concatenate(self.vertices), self.faces


def _nodes(a: float, b: float, h: float, minimum: int = 1) -> np.ndarray:
    """Uniform nodes from a to b, spacing at most about h."""
    n = max(minimum, int(math.ceil(abs(b - a) / h - 1e-9)))
    return np.linspace(a, b, n + 1)


def naca_half_thickness(xi: np.ndarray, thickness_ratio: float) -> np.ndarray:
    """Half thickness / chord of a NACA 00xx section with a closed trailing edge, at
    xi = distance from the leading edge / chord (0 at both ends; maximum thickness
    ``thickness_ratio`` at xi = 0.3; section area 0.685 t c^2)."""
    xi = np.clip(np.asarray(xi, dtype=float), 0.0, 1.0)
    yt = 5.0 * thickness_ratio * (0.2969 * np.sqrt(xi) - 0.1260 * xi - 0.3516 * xi**2
                                  + 0.2843 * xi**3 - 0.1036 * xi**4)
    return np.where((xi <= 0.0) | (xi >= 1.0), 0.0, np.maximum(yt, 0.0))


@dataclass
class _FinPiece:
    """One exposed part of a fin in a local frame (x, s, n): s outward along e_s, n along
    e_n = e_x x e_s; the section is a NACA 00xx of chord ``x_fwd - x_aft`` about
    n = n0. ``attached``: the root lies on the hull cylinder (else a root cap at s_root).
    """

    name: str
    e_s: np.ndarray
    e_n: np.ndarray
    x_aft: float
    x_fwd: float
    n0: float
    thickness_ratio: float
    s_tip: float
    attached: bool
    s_root: float = 0.0

    @property
    def chord(self) -> float:
        return self.x_fwd - self.x_aft

    @property
    def half_thickness_max(self) -> float:
        return 0.5 * self.thickness_ratio * self.chord

    def half_thickness(self, x: np.ndarray) -> np.ndarray:
        xi = (self.x_fwd - np.asarray(x, dtype=float)) / self.chord
        inside = (xi > 0.0) & (xi < 1.0)
        return np.where(inside, self.chord * naca_half_thickness(xi, self.thickness_ratio),
                        0.0)

    def chord_nodes(self, h: float) -> np.ndarray:
        """Cosine-spaced chordwise stations (fine at the leading and trailing edges)."""
        n = max(4, int(math.ceil(1.5 * self.chord / h)))
        return self.x_fwd - self.chord * 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))

    def point(self, x, s, n) -> np.ndarray:
        x, s, n = np.broadcast_arrays(np.asarray(x, float), np.asarray(s, float),
                                      np.asarray(n, float))
        return (x[..., None] * np.array([1.0, 0.0, 0.0]) + s[..., None] * self.e_s
                + n[..., None] * self.e_n)


def _fin_pieces(fin: Fin, radius: float, length: float) -> list[_FinPiece]:
    """Exposed parts of one fin (see the module docstring)."""
    pos = np.asarray(fin.position, dtype=float)
    chord, span, tr = float(fin.chord), float(fin.span), float(fin.thickness_ratio)
    x_aft, x_fwd = pos[0] - chord / 2.0, pos[0] + chord / 2.0
    if chord > length:
        raise ValueError(f"fin {fin.name!r}: chord {chord} m longer than the hull {length} m")
    shift = max(0.0, -length / 2.0 - x_aft) - max(0.0, x_fwd - length / 2.0)
    if shift != 0.0:
        warnings.warn(f"fin {fin.name!r} overhangs the hull end; its chord is shifted by "
                      f"{shift:+.3f} m for the mesh", stacklevel=4)
        x_aft, x_fwd = x_aft + shift, x_fwd + shift
    half_t = 0.5 * tr * chord
    ex = np.array([1.0, 0.0, 0.0])
    pieces = []
    if fin.orientation == HORIZONTAL:
        y0, z0 = pos[1], pos[2]
        for tag, e_s, s_in, s_tip in (("stbd", np.array([0.0, 1.0, 0.0]), y0 - span / 2.0,
                                       y0 + span / 2.0),
                                      ("port", np.array([0.0, -1.0, 0.0]), -y0 - span / 2.0,
                                       span / 2.0 - y0)):
            e_n = np.cross(ex, e_s)
            n0 = z0 * float(e_n[2])
            if s_tip <= radius:
                continue  # this side of the fin is inside the hull
            attached = s_in < math.sqrt(max(radius**2 - (abs(n0) + half_t) ** 2, 0.0))
            if attached and abs(n0) + half_t >= radius:
                raise ValueError(f"fin {fin.name!r}: its section (|z| up to "
                                 f"{abs(n0) + half_t:.3f} m) does not fit on the hull")
            pieces.append(_FinPiece(f"{fin.name}_{tag}", e_s, e_n, x_aft, x_fwd, n0, tr,
                                    s_tip, attached, max(s_in, 0.0)))
        if not pieces:
            warnings.warn(f"fin {fin.name!r} lies inside the hull and is not meshed",
                          stacklevel=4)
    else:
        e_s = np.array([0.0, 0.0, 1.0 if pos[2] > 0.0 else -1.0])  # on top unless below
        e_n = np.cross(ex, e_s)
        n0 = pos[1] * float(e_n[1])
        if abs(n0) + half_t >= radius:
            raise ValueError(f"fin {fin.name!r}: its lateral offset puts it off the hull")
        pieces.append(_FinPiece(fin.name, e_s, e_n, x_aft, x_fwd, n0, tr, radius + span,
                                True))
    return pieces


def _mesh_fin(surf: _Surface, p: _FinPiece, radius: float, h: float, xs: np.ndarray) -> None:
    """Panels of one fin: its two sides (meeting at the leading and trailing edges), the
    tip and, for a detached piece, the root cap; chordwise stations xs."""
    yt = p.half_thickness(xs)
    span_in = p.s_tip - (radius if p.attached else p.s_root)
    sig = _nodes(0.0, 1.0, h / span_in, 2)
    for sign in (1.0, -1.0):  # the two sides
        n = np.repeat((p.n0 + sign * yt)[:, None], len(sig), axis=1)
        root = np.sqrt(radius**2 - n**2) if p.attached else np.full_like(n, p.s_root)
        s = root + sig[None, :] * (p.s_tip - root)
        surf.grid(p.point(xs[:, None], s, n), sign * p.e_n)
    eta = _nodes(-1.0, 1.0, h / max(p.half_thickness_max, 1e-12), 1)
    n = p.n0 + yt[:, None] * eta[None, :]
    surf.grid(p.point(xs[:, None], p.s_tip, n), p.e_s)
    if not p.attached:
        surf.grid(p.point(xs[:, None], p.s_root, n), -p.e_s)


@dataclass
class _Band:
    """Attached fins sharing a root line around the hull (same e_s and n0), e.g. the
    starboard halves of the main wing and of the tail wing."""

    pieces: list[_FinPiece]

    def half_thickness(self, x: np.ndarray) -> np.ndarray:
        return sum(p.half_thickness(x) for p in self.pieces)

    def angle(self, x: np.ndarray, side: float, radius: float) -> np.ndarray:
        """Angle (from +y toward +z) of the band's edge n = n0 + side * t(x)/2 on the hull."""
        p = self.pieces[0]
        n = p.n0 + side * self.half_thickness(x)
        pt = p.point(0.0 * n, np.sqrt(radius**2 - n**2), n)
        return np.arctan2(pt[..., 2], pt[..., 1])

    def extent(self, radius: float) -> tuple[float, float]:
        """Angles of the band's widest section, (lower edge, upper edge)."""
        p = self.pieces[0]
        t = max(q.half_thickness_max for q in self.pieces)
        ends = [np.arctan2(*(p.point(0.0, math.sqrt(radius**2 - n**2), n)[[2, 1]]))
                for n in (p.n0 - t, p.n0 + t)]
        return float(ends[0]), float(ends[1])


def _bands(pieces: list[_FinPiece]) -> list[_Band]:
    bands: list[_Band] = []
    for p in pieces:
        for b in bands:
            q = b.pieces[0]
            if np.allclose(q.e_s, p.e_s) and abs(q.n0 - p.n0) < 1e-9:
                for other in b.pieces:
                    if p.x_aft < other.x_fwd - 1e-9 and other.x_aft < p.x_fwd - 1e-9:
                        raise ValueError(f"fins {other.name!r} and {p.name!r} overlap")
                b.pieces.append(p)
                break
        else:
            bands.append(_Band([p]))
    return bands


def _vehicle_surface(vehicle: Vehicle, resolution: int) -> tuple[np.ndarray, list[list[int]]]:
    """Vertices (towjax body axes, m) and faces of the hull-and-fins surface."""
    if vehicle.hull_profile != "cylinder":
        raise NotImplementedError("mesh_vehicle meshes a cylindrical hull only "
                                  f"(hull_profile={vehicle.hull_profile!r})")
    L, R = float(vehicle.hull_length), float(vehicle.hull_diameter) / 2.0
    if resolution < 6:
        raise ValueError(f"resolution {resolution}: use at least 6 panels around the hull")
    h = 2.0 * math.pi * R / resolution
    dphi = 2.0 * math.pi / resolution
    pieces = [p for f in vehicle.fins for p in _fin_pieces(f, R, L)]
    surf = _Surface()
    for p in pieces:
        if not p.attached:
            _mesh_fin(surf, p, R, h, p.chord_nodes(h))
    attached = [p for p in pieces if p.attached]

    # hull stations: the attached fins' chord stations, uniform ones elsewhere
    required = np.unique(np.concatenate([[-L / 2.0, L / 2.0]]
                                        + [p.chord_nodes(h) for p in attached]))
    uniform = np.linspace(-L / 2.0, L / 2.0, int(math.ceil(L / h)) + 1)
    xs = np.unique(np.concatenate([required, [
        u for u in uniform
        if not any(p.x_aft - 1e-9 < u < p.x_fwd + 1e-9 for p in attached)
        and np.min(np.abs(required - u)) > 0.3 * h]]))

    # angles around the hull: two moving lines per band (its root edges, which meet where
    # the band has no fin) and fixed nodes between the bands; the seam in the widest gap
    bands = _bands(attached)
    extents = [b.extent(R) for b in bands]
    columns: list[tuple[float, Any]] = []  # (angle for ordering, fixed angle or band edge)
    if bands:
        half = np.array([0.5 * np.mod(b - a, 2.0 * np.pi) for a, b in extents])
        centres = np.mod(np.array([a for a, _ in extents]) + half, 2.0 * np.pi)
        order = np.argsort(centres)
        bands = [bands[k] for k in order]
        lo, hi = centres[order] - half[order], centres[order] + half[order]
        nxt = np.roll(lo, -1) + np.where(np.arange(len(lo)) == len(lo) - 1, 2.0 * np.pi, 0.0)
        gaps = nxt - hi
        if np.any(gaps < 2e-3 * dphi) or np.any(hi - lo > np.pi):
            raise ValueError("fins too close to each other around the hull")
        g = int(np.argmax(gaps))
        seam = hi[g] + 0.5 * gaps[g]
        for k, b in enumerate(bands):
            base = seam + np.mod(lo[k] - seam, 2.0 * np.pi)
            columns += [(base, (b, -1.0)), (base + (hi[k] - lo[k]), (b, 1.0))]
            gap_lo, gap_hi = base + (hi[k] - lo[k]), base + (hi[k] - lo[k]) + gaps[k]
            for u in seam + dphi * (np.arange(resolution) + 0.5):
                for w in (u, u + 2.0 * np.pi):
                    if gap_lo + 0.3 * dphi < w < gap_hi - 0.3 * dphi:
                        columns.append((w, float(w)))
    else:
        seam = 0.0
        columns = [(u, float(u)) for u in dphi * np.arange(resolution)]
    columns.sort(key=lambda c: c[0])
    phi = np.empty((len(xs), len(columns) + 1))
    in_band = np.zeros(len(columns), dtype=bool)
    for k, (ref, col) in enumerate(columns):
        if isinstance(col, float):
            phi[:, k] = col
        else:
            band, side = col
            ang = band.angle(xs, side, R)
            phi[:, k] = ref + np.mod(ang - ref + np.pi, 2.0 * np.pi) - np.pi
            in_band[k] = side < 0.0  # the panel from this column to the next is in the band
    phi[:, -1] = phi[:, 0] + 2.0 * np.pi
    if np.any(np.diff(phi, axis=1) < -1e-12):
        raise ValueError("could not order the hull's nodes around the fins' roots")

    # the attached fins, through the hull's stations along their roots (a conforming seam)
    for p in attached:
        _mesh_fin(surf, p, R, h, xs[(xs > p.x_aft - 1e-9) & (xs < p.x_fwd + 1e-9)])

    # hull side, less the fins' root footprints (the band panels)
    X = np.repeat(xs[:, None], phi.shape[1], axis=1)
    side = np.stack([X, R * np.cos(phi), R * np.sin(phi)], axis=-1)
    keep = np.repeat(~in_band[None, :], len(xs) - 1, axis=0)
    surf.grid(side, lambda c: np.array([0.0, c[1], c[2]]), keep)  # radial, outward

    # end caps: rings through the same angles, a fan of triangles at the centre
    nr = max(1, int(math.ceil(R / h)))
    radii = np.linspace(0.0, R, nr + 1)[1:]
    for i_end, sign in ((-1, 1.0), (0, -1.0)):
        x_end, ph = xs[i_end], phi[i_end]
        rings = np.stack([np.full((nr, len(ph)), x_end), radii[:, None] * np.cos(ph),
                          radii[:, None] * np.sin(ph)], axis=-1)
        surf.grid(rings, np.array([sign, 0.0, 0.0]))
        tri = np.concatenate([[[x_end, 0.0, 0.0]], rings[0]])
        fan = [[0, 1 + j, 2 + j] for j in range(len(ph) - 1)]
        area_x = sum(np.cross(tri[f[1]] - tri[0], tri[f[2]] - tri[0])[0] for f in fan)
        if area_x * sign < 0.0:
            fan = [f[::-1] for f in fan]
        surf.add(tri, fan)
    return surf.arrays()


# ---- public API ------------------------------------------------------------------------
def mesh_vehicle(vehicle: Vehicle, resolution: int = DEFAULT_RESOLUTION, name: str = "vehicle"):
    """A Capytaine ``FloatingBody`` of the vehicle's hull and fins, with its six rigid-body
    DOFs about the body origin.

    Args:
        vehicle: the :class:`~towjax.vehicle.Vehicle` (its hull length and diameter, m,
            and fins; see the module docstring for the geometry).
        resolution: panels around the hull circumference; the target panel edge,
            pi D / resolution (m), is used on the hull and on the fins.
        name: the body's name.

    Returns a ``capytaine.FloatingBody`` in **Capytaine's axes** (x forward, y port,
    z up; ``(x, -y, -z)`` of towjax's body axes), origin at the hull centre, with DOFs
    Surge, Sway, Heave, Roll, Pitch, Yaw (rotation centre (0, 0, 0)). Its normals
    point into the fluid.
    """
    cpt = _capytaine()
    vertices, faces = _vehicle_surface(vehicle, int(resolution))
    vertices = vertices * np.array([1.0, -1.0, -1.0])  # towjax -> Capytaine axes
    with _quiet_capytaine():
        mesh = cpt.Mesh(vertices, faces, name=f"{name}_mesh")
        return cpt.FloatingBody(mesh=mesh, dofs=cpt.rigid_body_dofs(rotation_center=(0, 0, 0)),
                                name=name)


def mesh_spheroid(length: float, diameter: float, resolution: int = DEFAULT_RESOLUTION,
                  name: str = "spheroid"):
    """A Capytaine ``FloatingBody`` of a prolate spheroid (a sphere when length ==
    diameter), axis along x, centred on the origin, with the six rigid-body DOFs about
    the origin; for checks against Lamb's added-mass factors.

    Args:
        length, diameter: m.
        resolution: panels around the circumference; the meridian gets
            ``resolution / 2`` panels, cosine-spaced (fine at the poles).
        name: the body's name.
    """
    cpt = _capytaine()
    a, b = 0.5 * float(length), 0.5 * float(diameter)
    n_phi = max(6, int(resolution))
    n_theta = max(3, int(math.ceil(n_phi / 2)))
    theta = np.linspace(0.0, np.pi, n_theta + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, n_phi + 1)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    pts = np.stack([-a * np.cos(T), b * np.sin(T) * np.cos(P), b * np.sin(T) * np.sin(P)],
                   axis=-1)
    surf = _Surface()
    surf.grid(pts, lambda c: c)  # convex about the origin: the centre points outward
    vertices, faces = surf.arrays()
    with _quiet_capytaine():
        mesh = cpt.Mesh(vertices, faces, name=f"{name}_mesh")
        return cpt.FloatingBody(mesh=mesh, dofs=cpt.rigid_body_dofs(rotation_center=(0, 0, 0)),
                                name=name)


def added_mass_of_body(body, water_density: float = 1025.0) -> np.ndarray:
    """The 6x6 unbounded-fluid added mass of a Capytaine body whose DOFs are the six rigid
    ones (Surge ... Yaw), in the body's own (Capytaine) axes, symmetrised.

    Args:
        body: a ``capytaine.FloatingBody`` with DOFs Surge, Sway, Heave, Roll, Pitch,
            Yaw (e.g. from :func:`mesh_vehicle` or ``capytaine.rigid_body_dofs``).
        water_density: rho, kg/m^3.

    Uses the direct (Green's identity) BEM with the Rankine Green function only
    (``free_surface=inf``, ``water_depth=inf``, ``omega=inf``; no free-surface
    tabulation is built). Units: kg, kg m, kg m^2.
    """
    cpt = _capytaine()
    with _quiet_capytaine():
        try:  # no tabulation: only the Rankine part is used without a free surface
            gf = cpt.Delhommeau(tabulation_nr=0, tabulation_nz=0, tabulation_cache_dir=None)
        except TypeError:  # Capytaine < 2.3 has no tabulation cache (nor needs one here)
            gf = cpt.Delhommeau(tabulation_nr=0, tabulation_nz=0)
        solver = cpt.BEMSolver(green_function=gf)
        dofs = [d for d in _CPT_DOFS if d in body.dofs]
        if len(dofs) != 6:
            raise ValueError(f"the body needs the six rigid-body DOFs, has {list(body.dofs)}")
        A = np.zeros((6, 6))
        for j, dof in enumerate(dofs):
            problem = cpt.RadiationProblem(body=body, radiating_dof=dof, free_surface=np.inf,
                                           water_depth=np.inf, omega=np.inf,
                                           rho=float(water_density))
            result = solver.solve(problem, method="direct", keep_details=False)
            A[:, j] = [float(result.added_mass[d]) for d in dofs]
    return 0.5 * (A + A.T)


def added_mass_bem(vehicle: Vehicle, water_density: float = 1025.0,
                   resolution: int = DEFAULT_RESOLUTION) -> np.ndarray:
    """The vehicle's 6x6 added-mass matrix M_A by the panel method, unbounded fluid.

    Args:
        vehicle: the vehicle (geometry as in :func:`mesh_vehicle`).
        water_density: rho, kg/m^3.
        resolution: panels around the hull circumference (see :func:`mesh_vehicle`).

    Returns numpy (6, 6) in towjax's body axes (x forward, y starboard, z down) and DOF
    order (surge, sway, heave, roll, pitch, yaw), rotations about the body origin;
    symmetric; kg, kg m, kg m^2. It can be given as ``Vehicle(added_mass=...)``.
    """
    return _body_added_mass_towjax(mesh_vehicle(vehicle, resolution), water_density)


def _body_added_mass_towjax(body, water_density: float) -> np.ndarray:
    """added_mass_of_body, converted from Capytaine's axes to towjax's."""
    A = added_mass_of_body(body, water_density)
    return _AXES_SIGN[:, None] * A * _AXES_SIGN[None, :]


def _vehicle_metadata(vehicle: Vehicle) -> dict[str, Any]:
    return dict(
        hull_length=float(vehicle.hull_length), hull_diameter=float(vehicle.hull_diameter),
        hull_profile=vehicle.hull_profile,
        fins=[dict(name=f.name, orientation=f.orientation, chord=float(f.chord),
                   span=float(f.span), thickness_ratio=float(f.thickness_ratio),
                   position=[float(v) for v in np.asarray(f.position)]) for f in vehicle.fins])


def cache_added_mass(vehicle: Vehicle, path: str | Path, water_density: float = 1025.0,
                     resolution: int = DEFAULT_RESOLUTION, matrix: np.ndarray | None = None,
                     n_panels: int | None = None) -> np.ndarray:
    """Compute (unless ``matrix`` is given) the BEM added mass and save it to ``path``.

    The ``.npz`` file holds ``added_mass`` (6, 6; kg, kg m, kg m^2, towjax body axes) and
    ``metadata`` (a JSON string: Capytaine version, resolution, number of panels, water
    density, hull dimensions and fins), so a configuration can point to the file and
    :func:`load_added_mass` can read it without Capytaine. ``matrix`` and ``n_panels``
    (the mesh's, counted again if not given) let a computed result be stored as is.
    Returns the matrix.
    """
    cpt = _capytaine()
    if matrix is None or n_panels is None:
        body = mesh_vehicle(vehicle, resolution)
        n_panels = int(body.mesh.nb_faces)
        if matrix is None:
            matrix = _body_added_mass_towjax(body, water_density)
    meta = dict(capytaine_version=cpt.__version__, resolution=int(resolution),
                n_panels=int(n_panels), water_density=float(water_density),
                axes="towjax body: x forward, y starboard, z down; origin hull centre",
                dofs=list(DOF_NAMES), units="kg, kg m, kg m^2", **_vehicle_metadata(vehicle))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:  # a file object: numpy adds no ".npz" to the name
        np.savez(fh, added_mass=np.asarray(matrix, dtype=float), metadata=json.dumps(meta))
    return np.asarray(matrix, dtype=float)


def load_added_mass(path: str | Path, *, return_metadata: bool = False):
    """Read a matrix written by :func:`cache_added_mass` (no Capytaine needed).

    Returns the (6, 6) numpy matrix (kg, kg m, kg m^2, towjax body axes), or
    ``(matrix, metadata dict)`` when ``return_metadata``.
    """
    with np.load(Path(path), allow_pickle=False) as data:
        matrix = np.array(data["added_mass"], dtype=float)
        meta = json.loads(str(data["metadata"]))
    if matrix.shape != (6, 6):
        raise ValueError(f"{path}: added_mass has shape {matrix.shape}, expected (6, 6)")
    return (matrix, meta) if return_metadata else matrix


def compare_with_strip_theory(vehicle: Vehicle, water: Water | None = None,
                              resolution: int = DEFAULT_RESOLUTION,
                              bem: np.ndarray | None = None) -> dict[str, Any]:
    """BEM and strip-theory added mass side by side.

    Args:
        vehicle: the vehicle.  water: its density is used (default sea water 1025 kg/m^3).
        resolution: BEM mesh resolution.  bem: a precomputed BEM matrix (skips the solve).

    Returns a dict: ``bem`` and ``strip`` (numpy 6x6, kg, kg m, kg m^2), ``dofs`` (names),
    ``diagonal_relative_difference`` ((6,), (bem - strip) / strip of the diagonal terms),
    ``resolution``, ``solve_time_s``.
    """
    water = Water() if water is None else water
    t0 = time.perf_counter()
    if bem is None:
        bem = added_mass_bem(vehicle, float(water.density), resolution)
    elapsed = time.perf_counter() - t0
    strip = np.asarray(vehicle.strip_theory_added_mass(water), dtype=float)
    d_strip = np.diag(strip)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(d_strip != 0.0, (np.diag(bem) - d_strip) / d_strip, np.nan)
    return dict(bem=np.asarray(bem, dtype=float), strip=strip, dofs=DOF_NAMES,
                diagonal_relative_difference=rel, resolution=int(resolution),
                solve_time_s=elapsed)


def format_comparison(result: dict[str, Any]) -> str:
    """A text table of :func:`compare_with_strip_theory`'s diagonal and main couplings."""
    bem, strip = result["bem"], result["strip"]
    def unit(i: int, j: int) -> str:
        return ("kg", "kg m", "kg m^2")[(i >= 3) + (j >= 3)]

    lines = [f"{'term':<14}{'unit':<8}{'BEM':>12}{'strip':>12}{'BEM/strip-1':>13}"]
    for i, name in enumerate(DOF_NAMES):
        rel = result["diagonal_relative_difference"][i]
        lines.append(f"{'M_' + name:<14}{unit(i, i):<8}{bem[i, i]:12.2f}{strip[i, i]:12.2f}"
                     f"{rel * 100:12.1f}%")
    for (i, j), name in (((2, 4), "heave-pitch"), ((1, 5), "sway-yaw"),
                         ((1, 3), "sway-roll"), ((3, 5), "roll-yaw"), ((0, 4), "surge-pitch"),
                         ((0, 2), "surge-heave")):
        rel = (bem[i, j] - strip[i, j]) / strip[i, j] if strip[i, j] != 0 else float("nan")
        lines.append(f"{'M_' + name:<14}{unit(i, j):<8}{bem[i, j]:12.2f}{strip[i, j]:12.2f}"
                     + (f"{rel * 100:12.1f}%" if np.isfinite(rel) else f"{'-':>13}"))
    return "\n".join(lines)


def paper_vehicle_table(path: str | Path, resolution: int = DEFAULT_RESOLUTION) -> str:
    """The BEM added mass of :func:`towjax.presets.paper_vehicle` (sea water, 1025 kg/m^3),
    cached to ``path`` (:func:`cache_added_mass`); returns the comparison with strip theory
    as text (:func:`format_comparison`) under a line naming the mesh and the solve times
    (``towjax bem``)."""
    vehicle, water = paper_vehicle(), Water(1025.0, 9.81)
    cpt = _capytaine()
    t0 = time.perf_counter()
    body = mesh_vehicle(vehicle, resolution)
    t1 = time.perf_counter()
    matrix = _body_added_mass_towjax(body, float(water.density))
    t2 = time.perf_counter()
    result = compare_with_strip_theory(vehicle, water, resolution, bem=matrix)
    cache_added_mass(vehicle, path, float(water.density), resolution, matrix,
                     body.mesh.nb_faces)
    return (f"paper vehicle, Capytaine {cpt.__version__}, resolution {resolution} "
            f"({body.mesh.nb_faces} panels; mesh {t1 - t0:.1f} s, solve {t2 - t1:.1f} s), "
            f"rho = {water.density} kg/m^3, unbounded fluid\n" + format_comparison(result))

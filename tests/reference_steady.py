"""Independent steady-tow reference: a cable towing a point body (numpy/scipy only).

This module does not import towjax. It follows the model specification
(docs/model.md: frames, cable residual, boundary conditions, steady state):

* Inertial frame X forward, Y starboard, Z down; cable arc length ``s`` is the
  unstretched length, ``s = 0`` at the body, ``s = L`` at the ship.
* Local frame ``D(vt, vp) = Ry(vt) Rz(vp)`` with columns
  ``t = (cos vt cos vp, sin vp, -sin vt cos vp)``,
  ``n = (-cos vt sin vp, cos vp, sin vt sin vp)``, ``b = (sin vt, 0, cos vt)``.
* Static equilibrium of a cable element, ``d(T t)/ds + (0, 0, w0) + f = 0`` with
  ``dt/ds = vp_s n - cos(vp) vt_s b`` (from ``dD/ds = D [W_s]x``,
  ``W_s = (sin vp vt_s, cos vp vt_s, vp_s)``), projected on ``t, n, b``::

      T_s              = -(w0 t_Z + f_t)
      T vp_s           = -(w0 n_Z + f_n)
      T cos(vp) vt_s   =  (w0 b_Z + f_b)

  which is the momentum rows F4..F6 with ``a = 0`` (the signs agree).
* Point body (translation only, cable attached at its centre):
  ``0 = T0 t0 + (0, 0, (m_b - rho V_b) g) + 1/2 rho Cd A |Vr| Vr`` with
  ``Vr = current - ship_velocity``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp


def frame(vt: float, vp: float) -> np.ndarray:
    """Return ``D(vt, vp)`` whose columns are the unit vectors t, n, b (inertial)."""
    ct, st, cp, sp = np.cos(vt), np.sin(vt), np.cos(vp), np.sin(vp)
    return np.array(
        [
            [ct * cp, -ct * sp, st],
            [sp, cp, 0.0],
            [-st * cp, st * sp, ct],
        ]
    )


def angles_from_tangent(t: np.ndarray) -> tuple[float, float]:
    """Invert ``t = (cos vt cos vp, sin vp, -sin vt cos vp)`` for ``(vt, vp)``."""
    t = np.asarray(t, dtype=float) / np.linalg.norm(t)
    vp = float(np.arcsin(np.clip(t[1], -1.0, 1.0)))
    vt = float(np.arctan2(-t[2], t[0]))
    return vt, vp


def steady_tow_reference(
    *,
    length: float,
    diameter: float,
    mass_per_length: float,
    EA: float,
    Cdn: float,
    Cdt: float,
    rho: float,
    g: float,
    body_mass: float,
    body_volume: float,
    body_Cd: float,
    body_area: float,
    ship_velocity: Sequence[float] = (3.14, 0.0, 0.0),
    current: Sequence[float] = (0.0, 0.0, 0.0),
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> dict:
    """Steady straight tow of a point body by an elastic cable in a uniform current.

    Integrates ``(T, vt, vp, X, Y, Z)`` from the body (``s = 0``, ``R = 0``) to the
    ship (``s = L``) with DOP853. Returns a dict with the scalar summary
    (``depth_m``, ``layback_m``, ``top_tension_N``, ``bottom_tension_N``,
    ``top_angle_deg``, ``bottom_angle_deg``, ``vt_top``, ``vp_top``, ``vt_bottom``,
    ``vp_bottom``), arrays ``s, T, vt, vp, X, Y, Z`` on 2001 points, the dense
    solution ``dense`` (callable of s) and the wet weight ``w0``.
    Angles ``*_angle_deg`` are the cable's inclination below the horizontal seen
    from the ship, ``asin(sin vt cos vp)``, positive for a cable rising to the ship.
    """
    S = np.asarray(ship_velocity, dtype=float)
    Uc = np.asarray(current, dtype=float)
    d = diameter
    w0 = (mass_per_length - rho * np.pi * d**2 / 4.0) * g

    # Body equilibrium -> T0 t0.
    Vr = Uc - S
    body_force = np.array([0.0, 0.0, (body_mass - rho * body_volume) * g])
    body_force = body_force + 0.5 * rho * body_Cd * body_area * np.linalg.norm(Vr) * Vr
    T0_vec = -body_force
    T0 = float(np.linalg.norm(T0_vec))
    if T0 <= 0.0:
        raise ValueError("zero tension at the body: the steady problem is degenerate")
    vt0, vp0 = angles_from_tangent(T0_vec)

    rel = Uc - S  # water velocity relative to every cable point (inertial)

    def rhs(_s: float, y: np.ndarray) -> np.ndarray:
        T, vt, vp = y[0], y[1], y[2]
        if T <= 0.0:
            raise ValueError(f"non-positive tension {T} at s = {_s}")
        cvp = np.cos(vp)
        if abs(cvp) < 1e-12:
            raise ValueError(f"frame singularity cos(vp) = 0 at s = {_s}")
        D = frame(vt, vp)
        e = T / EA
        q = D.T @ rel
        sq = np.sqrt(1.0 + e)
        f_t = 0.5 * rho * np.pi * d * Cdt * abs(q[0]) * q[0] * sq
        qp = np.hypot(q[1], q[2])
        f_n = 0.5 * rho * d * Cdn * qp * q[1] * sq
        f_b = 0.5 * rho * d * Cdn * qp * q[2] * sq
        tZ, nZ, bZ = D[2, 0], D[2, 1], D[2, 2]
        T_s = -(w0 * tZ + f_t)
        vp_s = -(w0 * nZ + f_n) / T
        vt_s = (w0 * bZ + f_b) / (T * cvp)
        R_s = (1.0 + e) * D[:, 0]
        return np.array([T_s, vt_s, vp_s, *R_s])

    y0 = np.array([T0, vt0, vp0, 0.0, 0.0, 0.0])
    sol = solve_ivp(
        rhs, (0.0, length), y0, method="DOP853", rtol=rtol, atol=atol, dense_output=True
    )
    if not sol.success:
        raise RuntimeError(f"steady shooting failed: {sol.message}")
    yL = sol.y[:, -1]
    s = np.linspace(0.0, length, 2001)
    ys = sol.sol(s)

    def incl(vt: float, vp: float) -> float:
        return float(np.degrees(np.arcsin(np.sin(vt) * np.cos(vp))))

    return {
        "depth_m": float(-yL[5]),
        "layback_m": float(np.hypot(yL[3], yL[4])),
        # the ship is at (yL[3], yL[4]) from the body; it tows along +X
        "along_track_layback_m": float(yL[3]),
        "y_offset_m": float(-yL[4]),
        "top_tension_N": float(yL[0]),
        "bottom_tension_N": T0,
        "top_angle_deg": incl(yL[1], yL[2]),
        "bottom_angle_deg": incl(vt0, vp0),
        "vt_top": float(yL[1]),
        "vp_top": float(yL[2]),
        "vt_bottom": vt0,
        "vp_bottom": vp0,
        "w0": float(w0),
        "s": s,
        "T": ys[0],
        "vt": ys[1],
        "vp": ys[2],
        "X": ys[3],
        "Y": ys[4],
        "Z": ys[5],
        "dense": sol.sol,
    }


def _frame_derivative_check() -> float:
    """Max error of ``dD/ds = D [W_s]x`` by central differences (sign check)."""
    vt, vp, a, b, h = 0.7, 0.3, 0.37, -0.21, 1e-6
    dD = (frame(vt + a * h, vp + b * h) - frame(vt - a * h, vp - b * h)) / (2 * h)
    w = np.array([np.sin(vp) * a, np.cos(vp) * a, b])
    wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return float(np.abs(dD - frame(vt, vp) @ wx).max())


if __name__ == "__main__":
    base = dict(
        length=600.0,
        diameter=0.015,
        mass_per_length=2.5,
        EA=1e7,
        Cdn=1.5,
        Cdt=0.01,
        rho=1025.0,
        g=9.81,
        body_mass=530.0,
        body_volume=4.0 / 3.0 * np.pi * 0.4**3,
        body_Cd=0.5,
        body_area=np.pi * 0.4**2,
    )
    keys = (
        "depth_m",
        "layback_m",
        "top_tension_N",
        "bottom_tension_N",
        "top_angle_deg",
        "bottom_angle_deg",
        "vt_top",
        "vp_top",
        "vt_bottom",
        "vp_bottom",
    )

    def show(title: str, r: dict) -> None:
        """Print the scalar summary of a result."""
        print(title)
        for k in keys:
            print(f"  {k:18s} {r[k]: .12g}")

    print(f"frame derivative check (dD/ds = D[W]x): {_frame_derivative_check():.2e}")
    show("reference tow (3.14 m/s, no current):", steady_tow_reference(**base))

    L, EA = base["length"], base["EA"]
    no_drag = steady_tow_reference(**{**base, "Cdn": 0.0, "Cdt": 0.0, "body_Cd": 0.0})
    show("limit 1: no drag", no_drag)
    T0, w0 = no_drag["bottom_tension_N"], no_drag["w0"]
    depth_exact = L + (T0 * L + 0.5 * w0 * L**2) / EA  # = L (1 + mean strain)
    print(f"  expected depth {depth_exact:.12g}  err {no_drag['depth_m'] - depth_exact:.2e}")
    print(
        f"  expected T_top {T0 + w0 * L:.12g}  err {no_drag['top_tension_N'] - (T0 + w0 * L):.2e}"
    )

    co = steady_tow_reference(**base, current=(3.14, 0.0, 0.0))
    show("limit 2: current = ship velocity", co)
    T0 = co["bottom_tension_N"]
    depth_exact = L + (T0 * L + 0.5 * w0 * L**2) / EA
    print(f"  expected depth {depth_exact:.12g}  err {co['depth_m'] - depth_exact:.2e}")
    print(f"  expected T_top {T0 + w0 * L:.12g}  err {co['top_tension_N'] - (T0 + w0 * L):.2e}")

    oblique = steady_tow_reference(**base, current=(0.0, 0.5, 0.0))
    show("extra: 0.5 m/s cross current (+Y)", oblique)

"""Independent vehicle-equilibrium reference (numpy/scipy only; does not import towjax).

Static equilibrium of the towed vehicle in steady straight towing in the vertical
X-Z plane (docs/model.md: frames, the towed vehicle, steady state):

* Inertial X forward, Z down; body x forward, y starboard, z down, origin at the
  hull centre; pitch ``theta`` positive nose-up, no roll or yaw.
  ``E = [[c, 0, -s], [0, 1, 0], [s, 0, c]]`` maps inertial to body components.
* The vehicle moves at ``speed`` along +X through still water, so
  ``nu1 = E (speed, 0, 0)`` and ``omega = 0``.
* Loads in body axes, moments about the body origin (``r x F``):
  weight ``E (0, 0, m g)`` at ``r_G``; buoyancy ``E (0, 0, -rho g Vol)`` at ``r_B``;
  hull axial drag ``-1/2 rho (pi D^2/4) Cx |u| u`` and cross-flow drag
  ``-1/2 rho D Cdc |c_perp| (v, w) * L`` (uniform, no moment since omega = 0);
  each fin's lift along ``(c_n, -c_x)/U`` and drag along ``-(c_x, c_n)/U`` in the
  (x, n) plane, ``CL = eta CLa alpha_s tanh(alpha/alpha_s)``,
  ``CLa = pi AR / (1 + sqrt(1 + (AR/2)^2))``, ``CD = CD0 + CL^2/(pi e AR)``;
  the Munk term ``-C_A(nu) nu = (0, -(nu1 x (M11 nu1)))`` with a strip-theory
  ``M11 = diag(k1 rho Vol_hull, M22, M33)`` (Lamb's k1 for a prolate spheroid of
  the hull's L/D; ``M33 = rho pi (D/2)^2 L + sum_horizontal rho pi (c/2)^2 s``);
  tow force ``E F`` at ``r_T`` with ``F = T0 (cos vt0, 0, -sin vt0)`` (inertial,
  pointing from the vehicle toward the ship).
* Unknowns ``(theta, F_X, F_Z)``; equations: body x and z forces and the pitch
  moment vanish.
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.optimize import brentq, fsolve


def rot_E(theta: float) -> np.ndarray:
    """Inertial -> body rotation for zero roll and yaw."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def added_mass_linear(p: dict) -> np.ndarray:
    """Strip-theory M_A[:3, :3] (diagonal): Lamb's k1 surge, strip sway/heave."""
    rho, L, D = p["rho"], p["hull_length"], p["hull_diameter"]
    e = np.sqrt(1.0 - (D / L) ** 2)
    a0 = 2.0 * (1.0 - e**2) / e**3 * (0.5 * np.log((1.0 + e) / (1.0 - e)) - e)
    k1 = a0 / (2.0 - a0)
    vol_hull = np.pi / 6.0 * L * D**2  # spheroid of the same L/D
    strip = rho * np.pi * (D / 2.0) ** 2 * L
    m22 = m33 = strip
    for f in p["fins"]:
        plate = rho * np.pi * (f["chord"] / 2.0) ** 2 * f["span"]
        if f["orientation"] == "horizontal":
            m33 += plate
        else:
            m22 += plate
    return np.diag([k1 * rho * vol_hull, m22, m33])


def fin_force(f: dict, delta: float, nu1: np.ndarray, rho: float) -> np.ndarray:
    """Body-axis force of one fin (omega = 0, so the local velocity is nu1)."""
    n_idx = 2 if f["orientation"] == "horizontal" else 1
    cx, cn = nu1[0], nu1[n_idx]
    U = np.hypot(cx, cn)
    S, AR = f["chord"] * f["span"], f["span"] / f["chord"]
    alpha = delta + np.arctan2(cn, cx)
    cla = np.pi * AR / (1.0 + np.sqrt(1.0 + (AR / 2.0) ** 2))
    a_s = f["stall_angle"]
    CL = f["lift_effectiveness"] * cla * a_s * np.tanh(alpha / a_s)
    CD = f["cd0"] + CL**2 / (np.pi * f["oswald"] * AR)
    q = 0.5 * rho * U**2 * S
    fx = q * (CL * cn - CD * cx) / U
    fn = q * (-CL * cx - CD * cn) / U
    F = np.zeros(3)
    F[0], F[n_idx] = fx, fn
    return F


def loads(
    p: dict, theta: float, F_in: np.ndarray, d_main: float, d_tail: float, speed: float
) -> dict:
    """Body-axis (force, moment) of each contribution, keyed by name."""
    rho, g = p["rho"], p["g"]
    E = rot_E(theta)
    nu1 = E @ np.array([speed, 0.0, 0.0])
    out = {}

    def add(name, r, F, M=None):
        out[name] = (F, np.cross(np.asarray(r, float), F) if M is None else M)

    add("weight", p["cg"], E @ np.array([0.0, 0.0, p["mass"] * g]))
    add("buoyancy", p["cb"], E @ np.array([0.0, 0.0, -rho * g * p["volume"]]))
    L, D = p["hull_length"], p["hull_diameter"]
    u, v, w = nu1
    Fh = np.array(
        [
            -0.5 * rho * np.pi * D**2 / 4.0 * p["hull_axial_cd"] * abs(u) * u,
            -0.5 * rho * D * p["hull_crossflow_cd"] * np.hypot(v, w) * v * L,
            -0.5 * rho * D * p["hull_crossflow_cd"] * np.hypot(v, w) * w * L,
        ]
    )
    add("hull", np.zeros(3), Fh)
    deltas = iter([d_main, d_tail])
    for i, f in enumerate(p["fins"]):
        delta = next(deltas) if f["movable"] else 0.0
        add(f"fin{i}", f["position"], fin_force(f, delta, nu1, rho))
    MA = added_mass_linear(p)
    add("munk", np.zeros(3), np.zeros(3), -np.cross(nu1, MA @ nu1))
    add("tow", p["tow_point"], E @ F_in)
    return out


def vehicle_equilibrium_reference(
    params: dict, delta_main: float, delta_tail: float, speed: float
) -> dict:
    """Solve the vehicle's steady equilibrium for theta and the tow-point cable force."""

    def resid(x):
        th, FX, FZ = x
        tot = loads(params, th, np.array([FX, 0.0, FZ]), delta_main, delta_tail, speed)
        F = sum(v[0] for v in tot.values())
        M = sum(v[1] for v in tot.values())
        return np.array([F[0], F[2], M[1]])

    # Initial guess: theta = 0, cable force cancels all other loads.
    rest = loads(params, 0.0, np.zeros(3), delta_main, delta_tail, speed)
    F0 = -sum(v[0] for v in rest.values())
    x, _, ier, msg = fsolve(resid, [0.0, F0[0], F0[2]], xtol=1e-13, full_output=True)
    scale = params["mass"] * params["g"]  # residuals in N and N m
    if np.max(np.abs(resid(x))) > 1e-9 * scale:
        raise RuntimeError(f"fsolve failed (ier={ier}): {msg}")
    th, FX, FZ = x
    F_in = np.array([FX, 0.0, FZ])
    parts = loads(params, th, F_in, delta_main, delta_tail, speed)
    return {
        "theta_deg": float(np.degrees(th)),
        "T0_N": float(np.hypot(FX, FZ)),
        "vt0_deg": float(np.degrees(np.arctan2(-FZ, FX))),
        "F_inertial": F_in,
        "residual": resid(x),
        "nu1": rot_E(th) @ np.array([speed, 0.0, 0.0]),
        "added_mass_linear": added_mass_linear(params),
        "contributions": {k: {"force": v[0], "moment": v[1]} for k, v in parts.items()},
    }


def paper_params(volume: float, cg_x: float) -> dict:
    """Table 1 vehicle in the standard body frame (x forward, z down; docs/model.md: frames)."""
    fin = dict(lift_effectiveness=0.9, cd0=0.01, oswald=0.9, stall_angle=0.3)
    return dict(
        rho=1025.0,
        g=9.81,
        mass=530.0,
        volume=volume,
        cg=np.array([cg_x, 0.0, 0.05]),
        cb=np.zeros(3),
        tow_point=np.array([0.5, 0.0, -0.3]),
        hull_length=2.5,
        hull_diameter=0.4,
        hull_axial_cd=0.3,
        hull_crossflow_cd=1.1,
        fins=[
            dict(
                chord=0.7,
                span=2.3,
                position=np.array([0.5, 0.0, 0.0]),
                orientation="horizontal",
                movable=True,
                **fin,
            ),
            dict(
                chord=0.5,
                span=1.6,
                position=np.array([-1.0, 0.0, 0.0]),
                orientation="horizontal",
                movable=True,
                **fin,
            ),
            dict(
                chord=0.5,
                span=1.4,
                position=np.array([-1.0, 0.0, 0.0]),
                orientation="vertical",
                movable=False,
                **fin,
            ),
        ],
    )


if __name__ == "__main__":
    np.set_printoptions(precision=6, suppress=True)
    p = paper_params(0.2059, 0.2484)
    sol = vehicle_equilibrium_reference(p, np.radians(7.0), np.radians(0.4), 3.14)
    print(
        f"theta = {sol['theta_deg']:.8f} deg, T0 = {sol['T0_N']:.6f} N, "
        f"vt0 = {sol['vt0_deg']:.8f} deg"
    )
    print("F_inertial", sol["F_inertial"], " residual", sol["residual"])
    print("nu1", sol["nu1"], " M_A diag", np.diag(sol["added_mass_linear"]))
    for k, v in sol["contributions"].items():
        print(f"  {k:9s} F={v['force']}  M={v['moment']}")

    # Sanity check: no lift, no drag -> the cable carries the net weight vertically,
    # and pitch solves the scalar moment balance (weight at r_G, tow at r_T, Munk):
    #   -W (zg sin th + xg cos th) + (W - B)(zt sin th + xt cos th)
    #   + U^2 sin th cos th (M33 - M11) = 0.
    q = copy.deepcopy(p)
    q["hull_axial_cd"] = q["hull_crossflow_cd"] = 0.0
    for f in q["fins"]:
        f["lift_effectiveness"] = f["cd0"] = 0.0
    s = vehicle_equilibrium_reference(q, np.radians(7.0), np.radians(0.4), 3.14)
    W, B = q["mass"] * q["g"], q["rho"] * q["g"] * q["volume"]
    (xg, _, zg), (xt, _, zt) = q["cg"], q["tow_point"]
    MA = added_mass_linear(q)
    U = 3.14

    def m_pitch(th):
        return (
            -W * (zg * np.sin(th) + xg * np.cos(th))
            + (W - B) * (zt * np.sin(th) + xt * np.cos(th))
            + U**2 * np.sin(th) * np.cos(th) * (MA[2, 2] - MA[0, 0])
        )

    th_ref = np.degrees(brentq(m_pitch, -1.0, 1.0, xtol=1e-15))
    print(
        f"sanity: T0 = {s['T0_N']:.9f} vs W-B = {W - B:.9f}; vt0 = {s['vt0_deg']:.9f} (90);"
        f" theta = {s['theta_deg']:.9f} vs scalar {th_ref:.9f}"
    )
    assert abs(s["T0_N"] - (W - B)) < 1e-7 * (W - B)
    assert abs(s["vt0_deg"] - 90.0) < 1e-8
    assert abs(s["theta_deg"] - th_ref) < 1e-8
    print("sanity checks passed")

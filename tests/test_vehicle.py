"""The 6-DOF towed vehicle (docs/model.md: the towed vehicle)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference_vehicle import paper_params, vehicle_equilibrium_reference
from scipy.integrate import solve_ivp

import towjax as tj
from towjax import hydrodynamics as hd
from towjax import presets
from towjax.frames import euler_matrix

WATER = tj.Water(1025.0, 9.81)


@pytest.fixture(scope="module")
def vehicle():
    return presets.paper_vehicle()


def test_coriolis_is_energy_neutral_and_mass_matrix_spd(vehicle):
    rng = np.random.default_rng(0)
    M_rb = vehicle.rigid_body_mass()
    M_a = vehicle.added_mass_matrix(WATER)
    for _ in range(20):
        nu = jnp.asarray(rng.normal(size=6))
        for M in (M_rb, M_a):
            assert abs(float(nu @ hd.coriolis_force(M, nu))) < 1e-9 * float(nu @ M @ nu)
            C = hd.coriolis_matrix(M, nu)
            np.testing.assert_allclose(C @ nu, hd.coriolis_force(M, nu), atol=1e-10)
    M = np.asarray(vehicle.mass_matrix(WATER))
    np.testing.assert_allclose(M, M.T, atol=1e-9)
    assert np.linalg.eigvalsh(M).min() > 0


def test_rigid_body_terms_equal_gertler_hagen(vehicle):
    """M_RB nu_dot + C_RB(nu) nu equals the left sides of the paper's Eqs. 5-10."""
    rng = np.random.default_rng(1)
    m = vehicle.mass
    xg, yg, zg = np.asarray(vehicle.centre_of_gravity()) + np.array([0.0, 0.03, 0.0])
    inertia_cg = np.array([[40.0, -1.0, 2.0], [-1.0, 300.0, 0.5], [2.0, 0.5, 310.0]])
    rg = np.array([xg, yg, zg])
    # Gertler-Hagen's moments of inertia are about the body origin.
    Io = inertia_cg + m * (rg @ rg * np.eye(3) - np.outer(rg, rg))
    Ix, Iy, Iz = Io[0, 0], Io[1, 1], Io[2, 2]
    Ixy, Ixz, Iyz = -Io[0, 1], -Io[0, 2], -Io[1, 2]
    M_rb = hd.rigid_body_mass(m, jnp.asarray(rg), jnp.asarray(inertia_cg))
    for _ in range(5):
        u, v, w, p, q, r = rng.normal(size=6)
        ud, vd, wd, pd, qd, rd = rng.normal(size=6)
        X = m * (ud - v * r + w * q - xg * (q**2 + r**2) + yg * (p * q - rd) + zg * (p * r + qd))
        Y = m * (vd + u * r - w * p + xg * (p * q + rd) - yg * (p**2 + r**2) + zg * (q * r - pd))
        Z = m * (wd - u * q + v * p + xg * (p * r - qd) + yg * (q * r + pd) - zg * (p**2 + q**2))
        K = (Ix * pd + (Iz - Iy) * q * r + Ixy * (p * r - qd) - Iyz * (q**2 - r**2)
             - Ixz * (p * q + rd) + m * (yg * (wd - u * q + v * p) - zg * (vd + u * r - w * p)))
        Mm = (Iy * qd + (Ix - Iz) * p * r - Ixy * (q * r + pd) + Iyz * (p * q - rd)
              + Ixz * (p**2 - r**2) - m * (xg * (wd - u * q + v * p) - zg * (ud - v * r + w * q)))
        N = (Iz * rd + (Iy - Ix) * p * q - Ixy * (p**2 - q**2) - Iyz * (p * r + qd)
             + Ixz * (q * r - pd) + m * (xg * (vd + u * r - w * p) - yg * (ud - v * r + w * q)))
        nu, nud = jnp.array([u, v, w, p, q, r]), jnp.array([ud, vd, wd, pd, qd, rd])
        got = M_rb @ nud + hd.coriolis_force(M_rb, nu)
        np.testing.assert_allclose(got, [X, Y, Z, K, Mm, N], rtol=1e-10, atol=1e-9)


def test_strip_theory_hull_approaches_lamb_for_spheroids():
    """Strip theory gives k2 = 1 for a spheroid; Lamb's exact k2 -> 1 as L/D grows,
    and strip theory's error shrinks like (D/L)^2 log(L/D)."""
    errs = []
    for fineness in (4.0, 8.0, 16.0):
        L, D = 2.5, 2.5 / fineness
        veh = tj.Vehicle(hull_length=L, hull_diameter=D, fins=(), mass=100.0,
                         tow_point=jnp.zeros(3), hull_profile="spheroid")
        M = np.asarray(veh.added_mass_matrix(WATER))
        vol = np.pi / 6 * L * D**2
        k1, k2, kr = (float(k) for k in hd.lamb_k_factors(fineness))
        assert M[0, 0] == pytest.approx(k1 * 1025.0 * vol, rel=1e-12)  # Lamb's k1 by design
        assert M[1, 1] == pytest.approx(M[2, 2])
        assert M[2, 2] == pytest.approx(1025.0 * vol, rel=1e-12)  # exact strip integral
        errs.append(abs(M[2, 2] / (k2 * 1025.0 * vol) - 1.0))
        # pitch inertia: strip theory vs Lamb's k' on the spheroid's displaced inertia
        i_disp = 1025.0 * vol * (L**2 + D**2) / 20.0
        errs_r = abs(M[4, 4] / (kr * i_disp) - 1.0)
        assert errs_r < 0.6
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.02


def test_restoring_moments_and_sign_conventions(vehicle):
    rho_g_vol = 1025.0 * 9.81 * float(vehicle.displaced_volume())
    mg = vehicle.mass * 9.81
    cb = jnp.zeros(3)
    for dz, sign in ((0.05, -1.0), (-0.05, 1.0)):  # CG below CB restores; above overturns
        cg = jnp.array([0.0, 0.0, dz])
        roll = hd.restoring_load(mg, rho_g_vol, cg, cb, euler_matrix(0.1, 0.0, 0.0))
        pitch = hd.restoring_load(mg, rho_g_vol, cg, cb, euler_matrix(0.0, 0.1, 0.0))
        assert np.sign(float(roll[3])) == sign and np.sign(float(pitch[4])) == sign
    # a fin behind the CG pushed toward -z pitches the nose down
    u = jnp.array([3.0, 0, 0, 0, 0, 0])
    tail = hd.fin_load(0.5, 1.6, jnp.array([-1.0, 0, 0]), 2, 0.1, 0.9, 0.01, 0.9, 0.3, u, 1025.0)
    assert float(tail[2]) < 0 and float(tail[4]) < 0
    # the vertical tail behind the CG opposes a yaw rate
    yawing = jnp.array([3.0, 0, 0, 0, 0, 0.2])
    fin = hd.fin_load(0.5, 1.4, jnp.array([-1.0, 0, 0]), 1, 0.0, 0.9, 0.01, 0.9, 0.3, yawing,
                      1025.0)
    assert float(fin[5]) < 0
    # a horizontal fin moving down through the water gets lift toward -n (damping)
    sinking = jnp.array([3.0, 0, 0.3, 0, 0, 0])
    wing = hd.fin_load(0.7, 2.3, jnp.zeros(3), 2, 0.0, 0.9, 0.01, 0.9, 0.3, sinking, 1025.0)
    assert float(wing[2]) < 0


def _free_vehicle(vehicle):
    """No viscous forces, no gravity, no cable: kinetic energy is an invariant."""
    fins = tuple(dataclasses.replace(f, lift_effectiveness=0.0, cd0=0.0) for f in vehicle.fins)
    return dataclasses.replace(vehicle, fins=fins, hull_axial_cd=0.0, hull_crossflow_cd=0.0)


def _integrate_free(vehicle, z0, dt, n_steps):
    """The vehicle's own dynamics() with the box scheme's levels (trapezoid rule)."""
    water = tj.Water(1025.0, 0.0)
    scheme = tj.BoxScheme()
    y0 = jnp.zeros(6)  # no cable tension
    inputs = jnp.zeros(2)

    def residual(z_new, z_old):
        (lo, ln), zd = scheme.levels(z_old, None, z_new, 1.0 / dt)
        return 0.5 * (vehicle.dynamics(y0, lo, zd, jnp.zeros(3), inputs, water)
                      + vehicle.dynamics(y0, ln, zd, jnp.zeros(3), inputs, water))

    def step(z, _):
        def newton(_, x):
            return x - jnp.linalg.solve(jax.jacfwd(residual)(x, z), residual(x, z))
        z_new = jax.lax.fori_loop(0, 8, newton, z)
        return z_new, z_new

    _, zs = jax.jit(lambda z: jax.lax.scan(step, z, None, length=n_steps))(z0)
    return zs


def test_free_vehicle_conserves_energy_and_converges_at_second_order(vehicle):
    veh = _free_vehicle(vehicle)
    M = veh.mass_matrix(tj.Water(1025.0, 0.0))
    z0 = jnp.array([1.0, 0.2, -0.3, 0.3, 0.2, -0.25, 0.0, 0.0, 0.0])
    ke = lambda z: 0.5 * z[..., :6] @ M @ z[..., :6] if z.ndim == 1 else jnp.einsum(  # noqa: E731
        "ki,ij,kj->k", z[:, :6], M, z[:, :6]) * 0.5
    zs = _integrate_free(veh, z0, 0.01, 1000)
    drift = np.max(np.abs(np.asarray(ke(zs)) / float(ke(z0)) - 1.0))
    assert drift < 1e-5, drift

    # against an independent high-accuracy integration of M nu_dot = -C(nu) nu
    Mn = np.asarray(M)
    veh_loads = jax.jit(lambda nu: -hd.coriolis_force(veh.rigid_body_mass(), nu)
                        - hd.coriolis_force(veh.added_mass_matrix(tj.Water(1025.0, 0.0)), nu))
    ref = solve_ivp(lambda t, nu: np.linalg.solve(Mn, np.asarray(veh_loads(jnp.asarray(nu)))),
                    (0.0, 2.0), np.asarray(z0[:6]), rtol=1e-12, atol=1e-12).y[:, -1]
    errs = []
    for dt in (0.04, 0.02, 0.01):
        zs = _integrate_free(veh, z0, dt, int(round(2.0 / dt)))
        errs.append(np.max(np.abs(np.asarray(zs[-1, :6]) - ref)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.9) & (orders < 2.1)), (errs, orders)


@pytest.fixture(scope="module")
def paper50():
    system = presets.paper(50)
    d = presets.paper_deflections()
    return system, d, tj.steady_state(system, inputs=d)


def test_paper_preset_steady_state(paper50):
    system, _, ss = paper50
    st = ss.state
    depth = float(system.terminal.body_position(st.z, st.positions[0])[2])
    assert abs(depth - 253.6) <= 0.2
    assert abs(float(jnp.degrees(st.z[7]))) <= 0.1
    assert abs(float(st.z[6])) < 1e-10 and abs(float(st.z[8])) < 1e-10


def test_paper_steady_start_stays_put(paper50):
    system, d, ss = paper50
    r = tj.simulate(system, ss, dt=0.1, t_end=300.0, output_interval=10.0, inputs=d)
    assert np.max(np.abs(r.depth - r.depth[0])) < 1e-5
    assert np.max(np.abs(r.extra["pitch_deg"] - r.extra["pitch_deg"][0])) < 1e-6


def _step_response(paper50, d_main_deg, d_tail_deg, t_end=60.0):
    system, d, ss = paper50
    step = d + jnp.deg2rad(jnp.array([d_main_deg, d_tail_deg]))
    sched = tj.Schedule(times=jnp.array([2.0, 3.0]), values=jnp.stack([d, step]))
    return tj.simulate(system, ss, dt=0.1, t_end=t_end, output_interval=1.0, inputs=sched)


def test_positive_main_wing_step_raises_the_vehicle(paper50):
    r = _step_response(paper50, 2.0, 0.0)
    assert r.depth[-1] < r.depth[0] - 3.0
    assert np.allclose(r.extra["delta_main_deg"][-1], 9.0)


def test_positive_tail_step_pitches_nose_down(paper50):
    r = _step_response(paper50, 0.0, 0.5, t_end=20.0)
    assert r.extra["pitch_deg"][10] < r.extra["pitch_deg"][0] - 0.5
    assert np.allclose(r.extra["delta_tail_deg"][-1], 0.9)


def test_yaw_perturbation_decays_while_towed(paper50):
    system, d, ss = paper50
    st = ss.state
    z = st.z.at[8].set(0.05)  # 3 deg of yaw, body velocity consistent with the tow
    z = z.at[:3].set(euler_matrix(z[6], z[7], z[8]) @ jnp.array([3.14, 0.0, 0.0]))
    kicked = dataclasses.replace(ss, state=dataclasses.replace(st, z=z))
    r = tj.simulate(system, kicked, dt=0.1, t_end=60.0, output_interval=1.0, inputs=d)
    yaw = r.extra["yaw_deg"]
    assert np.max(np.abs(yaw[-10:])) < 0.2 * np.degrees(0.05), yaw[::5]


@pytest.mark.parametrize("deflections_deg", [(7.0, 0.4), (5.0, 0.0), (8.0, 1.0)])
def test_equilibrium_matches_independent_scipy_solve(vehicle, deflections_deg):
    """Attitude and cable-end force of steady towing vs tests/reference_vehicle.py (numpy +
    scipy.optimize, written independently from the equations of docs/model.md)."""
    params = paper_params(float(vehicle.displaced_volume()),
                          float(vehicle.centre_of_gravity()[0]))
    params["hull_axial_cd"] = vehicle.hull_axial_cd
    dm, dt = np.radians(deflections_deg)
    ref = vehicle_equilibrium_reference(params, dm, dt, 3.14)
    # the reference takes the surge added mass on the spheroid of the hull's L and D
    M = vehicle.added_mass_matrix(WATER).at[0, 0].set(ref["added_mass_linear"][0, 0])
    veh = dataclasses.replace(vehicle, added_mass=M)
    S = jnp.array([3.14, 0.0, 0.0])
    T0, vt0, vp0, z = veh.steady_end(S, jnp.zeros(3), jnp.radians(jnp.array(deflections_deg)),
                                     WATER)
    assert float(jnp.degrees(z[7])) == pytest.approx(ref["theta_deg"], abs=1e-7)
    assert float(T0) == pytest.approx(ref["T0_N"], rel=1e-9)
    assert float(jnp.degrees(vt0)) == pytest.approx(ref["vt0_deg"], abs=1e-7)
    assert abs(float(vp0)) < 1e-12

"""Taut, drag-free, weightless cable between an anchor and the ship's tow point:
wave speeds and the numerical damping of the time schemes (docs/model.md: discretisation)."""

import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax.frames import cable_frame
from towjax.solver import NewtonOptions

WATER = tj.Water(1025.0, 9.81)
DIAMETER = 0.015
RHO_A = 1025.0 * np.pi * DIAMETER**2 / 4  # displaced mass per length: wet weight zero
TENSION = 1000.0


def taut_system(n_segments: int, EA: float, ship: tj.ShipMotion) -> tj.TowSystem:
    cable = tj.Cable(length=100.0, diameter=DIAMETER, mass_per_length=RHO_A, EA=EA, Cdn=0.0,
                     Cdt=0.0, Ca_normal=1.0, n_segments=n_segments)
    return tj.TowSystem(cable=cable, terminal=tj.Anchor(tension=TENSION), ship=ship,
                        water=WATER)


def bump(direction: float, amplitude: float, start: float, width: float) -> tj.ShipMotion:
    """Tow point velocity: a smooth (cosine) bump of ``amplitude`` m/s along heading."""
    return tj.ShipMotion(
        speed_times=jnp.array([0.0, start, start + width / 2, start + width]),
        speeds=jnp.array([0.0, 0.0, amplitude, 0.0]),
        headings=jnp.full(1, direction), shape="cosine")


def node_velocity(r: tj.Results) -> np.ndarray:
    """(K, N+1, 3) inertial node velocities."""
    D = np.asarray(jnp.vectorize(cable_frame, signature="(),()->(3,3)")(
        r.y[..., 4], r.y[..., 5]))
    return np.einsum("knij,knj->kni", D, r.y[..., 1:4])


def arrival_time(t: np.ndarray, signal: np.ndarray) -> float:
    """Centroid in time of the pulse energy."""
    w = signal**2
    return float(np.sum(t * w) / np.sum(w))


def test_steady_taut_cable_is_straight_and_uniform():
    system = taut_system(50, 1e6, tj.ShipMotion.constant(0.0))
    ss = tj.steady_state(system)
    np.testing.assert_allclose(np.asarray(ss.state.y[:, 0]), TENSION, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ss.state.positions[-1, 0]
                                          - ss.state.positions[0, 0]),
                               100.0 * (1 + TENSION / 1e6), rtol=1e-12)


def test_transverse_wave_speed():
    """c = sqrt(T / (m + m_a)), per unit unstretched length: 52.5 m/s here."""
    system = taut_system(200, 1e7, bump(np.pi / 2, 0.02, 0.05, 0.2))
    ss = tj.steady_state(system)
    r = tj.simulate(system, ss, dt=0.0025, t_end=1.6, scheme=tj.BoxScheme())
    v = node_velocity(r)[..., 1]  # sideways (Y) velocity
    s = np.asarray(system.cable.node_arclength())
    i_near, i_far = 160, 80  # 20 m and 60 m from the ship, before any reflection
    lag = arrival_time(r.t, v[:, i_far]) - arrival_time(r.t, v[:, i_near])
    c = (s[i_near] - s[i_far]) / lag
    expected = np.sqrt(TENSION / (RHO_A + 1.0 * RHO_A))
    assert abs(c / expected - 1) < 0.02, (c, expected)


def test_longitudinal_wave_speed():
    """c = sqrt(EA / m), per unit unstretched length: 2350 m/s for EA = 1e6 N."""
    EA = 1e6
    system = taut_system(200, EA, bump(0.0, 0.01, 0.001, 0.004))
    ss = tj.steady_state(system)
    r = tj.simulate(system, ss, dt=5e-5, t_end=0.035, scheme=tj.BoxScheme())
    dT = r.y[..., 0] - TENSION
    s = np.asarray(system.cable.node_arclength())
    i_near, i_far = 160, 80
    lag = arrival_time(r.t, dT[:, i_far]) - arrival_time(r.t, dT[:, i_near])
    c = (s[i_near] - s[i_far]) / lag
    expected = np.sqrt(EA / RHO_A)
    assert abs(c / expected - 1) < 0.02, (c, expected)


@pytest.fixture(scope="module")
def kicked_runs():
    """An axial kick resolved by neither grid nor step (Courant number ~ 470)."""
    EA = 1e7
    ship = tj.ShipMotion(speed_times=jnp.array([0.0, 0.05, 0.1]),
                         speeds=jnp.array([0.0, 0.01, 0.0]), headings=jnp.zeros(1))
    system = taut_system(20, EA, ship)
    ss = tj.steady_state(system)
    runs = {}
    # A Newton tolerance well below the chatter measured: with the default 1e-9 a step
    # whose predictor is already within it takes no update, and what is left of the
    # kick after generalized-alpha has damped it (~1e-6 of it) is that tolerance's
    # noise, not the scheme's (1e-11 leaves 4e-9).
    options = NewtonOptions(tol=1e-11)
    for name, scheme in [("box", tj.BoxScheme()), ("alpha", tj.GeneralizedAlpha(0.5))]:
        runs[name] = tj.simulate(system, ss, dt=0.05, t_end=5.0, scheme=scheme, options=options)
    return runs


def chatter(r: tj.Results, window: slice) -> float:
    """RMS of the step-to-step (period 2 dt) component of the mid-cable tension."""
    T = r.y[:, 10, 0]
    second_diff = T[2:] - 2 * T[1:-1] + T[:-2]
    return float(np.sqrt(np.mean(second_diff[window] ** 2)))


def test_generalized_alpha_damps_what_the_box_scheme_leaves(kicked_runs):
    early, late = slice(5, 25), slice(-20, None)
    box, alpha = kicked_runs["box"], kicked_runs["alpha"]
    box_kept = chatter(box, late) / chatter(box, early)
    alpha_kept = chatter(alpha, late) / chatter(alpha, early)
    assert chatter(box, early) > 1e-3  # the kick does excite it
    assert box_kept > 0.5, box_kept  # box scheme: undamped
    assert alpha_kept < 1e-7, alpha_kept  # rho_inf = 0.5: gone within ~20 steps

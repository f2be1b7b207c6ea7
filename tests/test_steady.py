"""Steady towing vs an independent scipy integration; grid convergence (docs/model.md:
steady state)."""

import jax
import numpy as np
import pytest
from conftest import SPHERE_REFERENCE_ARGS, sphere_system, steady_summary
from reference_steady import steady_tow_reference

import towjax as tj


@pytest.fixture(scope="module")
def reference():
    return steady_tow_reference(**SPHERE_REFERENCE_ARGS)


@pytest.mark.parametrize("current", [(0.0, 0.0, 0.0), (0.0, 0.5, 0.0), (-0.4, 0.3, 0.0)])
def test_steady_shape_matches_scipy(current):
    """N = 400 on a grid refined toward the body, where the cable angle changes fastest
    (63 deg to 26 deg within the first ~100 m): depth, layback and top tension to 1e-6."""
    ref = steady_tow_reference(**SPHERE_REFERENCE_ARGS, current=current)
    system = sphere_system(400, grid_ratio=1.01, current=tj.UniformCurrent(np.array(current)))
    got = steady_summary(tj.steady_state(system), system)
    for key in ("depth_m", "layback_m", "top_tension_N"):
        assert abs(got[key] / ref[key] - 1.0) < 1e-6, (key, got[key], ref[key])
    # the signed along-track layback and the sideways offset (to starboard, +Y)
    for key in ("along_track_layback_m", "y_offset_m"):
        assert abs(got[key] - ref[key]) < 1e-6 * ref["layback_m"], (key, got[key], ref[key])
    assert abs(got["bottom_tension_N"] / ref["bottom_tension_N"] - 1.0) < 1e-6
    for key in ("top_angle_deg", "bottom_angle_deg"):
        assert abs(got[key] - ref[key]) < 1e-4, (key, got[key], ref[key])
    # 3-D: the out-of-plane angle at the ship matches too.
    y = np.asarray(tj.steady_state(system).state.y) if current[1] else None
    if y is not None:
        assert abs(y[-1, 5] - ref["vp_top"]) < 1e-6


def test_steady_grid_convergence_order(reference):
    """Observed order of the steady depth error on uniform grids N = 50, 100, 200."""
    systems = [sphere_system(n) for n in (50, 100, 200)]
    depths = [steady_summary(tj.steady_state(s), s)["depth_m"] for s in systems]
    order = np.log2((depths[1] - depths[0]) / (depths[2] - depths[1]))
    assert 1.8 < order < 2.2, (depths, order)
    # and the errors against the independent solution shrink by ~4 per halving
    errors = np.abs(np.array(depths) - reference["depth_m"])
    assert np.all(np.diff(errors) < 0)
    assert 3.2 < errors[0] / errors[1] < 4.8


def test_steady_is_a_fixed_point_of_the_step(sphere50):
    """The polished steady state solves the discrete step equations with Y^{i+1} = Y^i."""
    system, ss = sphere50
    assert float(ss.newton_residual) < 1e-11
    st = ss.state
    # every node moves with the ship (to the discretisation's accuracy near the body)
    D = np.stack([np.asarray(tj.frames.cable_frame(a, b)) for a, b in np.asarray(st.y[:, 4:6])])
    V = np.einsum("nij,nj->ni", D, np.asarray(st.y[:, 1:4]))
    assert np.max(np.abs(V[-1] - [3.14, 0, 0])) < 1e-12
    assert np.max(np.abs(V - [3.14, 0, 0])) < 0.01


def test_body_ahead_of_the_ship_has_a_negative_layback():
    """A current faster than the tow streams the cable ahead of the ship: the layback is
    negative (it is the signed distance astern), with no sideways offset."""
    system = sphere_system(20, current=tj.UniformCurrent(np.array([4.5, 0.0, 0.0])))
    got = steady_summary(tj.steady_state(system), system)
    assert got["along_track_layback_m"] < -100.0
    assert got["layback_m"] == pytest.approx(got["along_track_layback_m"], rel=1e-12)
    assert abs(got["y_offset_m"]) < 1e-9
    assert got["newton_iterations"] >= 1


def test_no_drag_hangs_vertically():
    """No drag anywhere: a vertical hang with T(s) = T0 + w0 s and depth L(1 + mean strain)."""
    system = sphere_system(40)
    cable = system.cable
    system = tj.TowSystem(
        tj.Cable(length=cable.length, diameter=cable.diameter,
                 mass_per_length=cable.mass_per_length, EA=cable.EA, Cdn=0.0, Cdt=0.0,
                 n_segments=40),
        tj.PointBody(mass=530.0, volume=system.terminal.volume, drag_coeff=0.0),
        system.ship, system.water, system.current)
    ss = tj.steady_state(system)
    st = ss.state
    w0 = float(cable.wet_weight(system.water))
    T0 = float(system.terminal.wet_weight(system.water))
    s = np.asarray(cable.node_arclength())
    np.testing.assert_allclose(np.asarray(st.y[:, 0]), T0 + w0 * s, rtol=1e-10)
    L, EA = cable.length, cable.EA
    depth = L + (T0 * L + w0 * L**2 / 2) / EA  # exact: strain is linear in s
    assert abs(float(st.positions[0, 2]) - depth) < 1e-8
    assert abs(float(st.positions[0, 0])) < 1e-8


def test_the_polish_compiles_in_the_background_while_the_first_guess_runs(compile_calls):
    """With a core free, the polish's program is built in a background thread from the
    guess's shapes (towjax.steady.steady_shapes) and is the one the steady state uses."""
    system = sphere_system(11)
    shapes = tj.steady.steady_shapes(system)
    ss = tj.steady_state(system)
    polish = [(how, main) for name, how, main in compile_calls if name.endswith("polish")]
    assert polish[0][0] in ("compiled", "disk") and not polish[0][1]
    assert [main for _, main in polish[1:]] == [True] * (len(polish) - 1) and len(polish) > 1
    built = [name for name, how, _ in compile_calls if how in ("compiled", "disk")]
    assert len(built) == len(set(built))
    for got, want in zip(jax.tree_util.tree_leaves(ss), jax.tree_util.tree_leaves(shapes),
                         strict=True):
        assert (got.shape, got.dtype, got.weak_type) == (want.shape, want.dtype, False)
    assert ss.newton_residual < 1e-9

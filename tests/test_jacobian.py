"""The step Jacobian's written-out cable blocks against forward-mode AD of the residual.

`towjax.system.step_jacobian` forms the cable's segment blocks from hand derivatives
(`towjax.cable.load_jacobian`, `residual_slopes`, `residual_state_jacobian`); the
references here are `jax.jacfwd` of the functions they differentiate, and of the whole
step residual, for both time schemes, the steady equations, a current, a graded grid
and tangential added mass.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax import cable as cable_mod
from towjax import presets
from towjax.simulation import _step_context
from towjax.system import from_solver_layout, step_jacobian, step_residual

WATER = tj.Water()


def random_points(rng, n):
    """Node unknowns Y = (T, u, v, w, vt, vp) and currents at n points; the last two
    points have (almost) no relative velocity, where the smoothed |.| of the drag acts."""
    y = np.column_stack([rng.uniform(500.0, 5e4, n), rng.normal(0.0, 2.0, (n, 3)),
                         rng.uniform(-3.0, 3.0, n), rng.uniform(-1.5, 1.5, n)])
    current = rng.normal(0.0, 0.5, (n, 3))
    y[-2:, 1:4] = 0.0
    current[-2:] = 0.0
    y[-1, 1] = 1e-7  # inside the smoothing scale of |q_t|
    return jnp.asarray(y), jnp.asarray(current)


CABLE = tj.Cable(Ca_tangential=0.3, Cdt=0.02)


def test_load_jacobian_matches_ad():
    y, current = random_points(np.random.default_rng(0), 12)
    got = cable_mod.load_jacobian(y, current, CABLE, WATER)
    ref = jax.vmap(jax.jacfwd(lambda y1, c1: cable_mod.node_terms(y1, c1, CABLE, WATER).load))(
        y, current)
    scale = np.max(np.abs(np.asarray(ref)), axis=(1, 2), keepdims=True)
    assert got.shape == (12, 3, 6)
    np.testing.assert_allclose(np.asarray(got) / scale, np.asarray(ref) / scale,
                               rtol=0, atol=1e-13)


def test_residual_derivatives_match_ad():
    rng = np.random.default_rng(1)
    y, current = random_points(rng, 10)
    y_s = jnp.asarray(rng.normal(0.0, 1e-2, (10, 6)) * np.array([1e3, 1, 1, 1, 1, 1]))
    y_t = jnp.asarray(rng.normal(0.0, 0.1, (10, 6)) * np.array([1e3, 1, 1, 1, 1, 1]))

    def F(y1, c1, s1, t1):
        return cable_mod.cable_residual(y1, s1, t1, c1, CABLE, WATER)

    ref_y, ref_s, ref_t = jax.vmap(jax.jacfwd(F, argnums=(0, 2, 3)))(y, current, y_s, y_t)
    terms = cable_mod.node_terms(y, current, CABLE, WATER)
    d_s, d_t = cable_mod.residual_slopes(terms, CABLE, WATER)
    d_y = cable_mod.residual_state_jacobian(
        terms, cable_mod.load_jacobian(y, current, CABLE, WATER), y_s, y_t, CABLE, WATER)
    for got, ref in ((d_y, ref_y), (d_s, ref_s), (d_t, ref_t)):
        scale = np.max(np.abs(np.asarray(ref)), axis=(1, 2), keepdims=True)
        np.testing.assert_allclose(np.asarray(got) / scale, np.asarray(ref) / scale,
                                   rtol=0, atol=1e-13)


@pytest.fixture(scope="module")
def paper_steady():
    system = presets.paper(6)
    system = dataclasses.replace(
        system, cable=dataclasses.replace(system.cable, grid_ratio=0.9, Ca_tangential=0.2),
        current=tj.UniformCurrent(jnp.asarray([0.3, -0.2, 0.05])))
    return system, tj.steady_state(system, inputs=presets.paper_deflections())


@pytest.mark.parametrize("scheme", [tj.BoxScheme(), tj.GeneralizedAlpha(0.3)],
                         ids=["box", "generalized-alpha"])
@pytest.mark.parametrize("steady", [False, True], ids=["step", "steady"])
def test_step_jacobian_is_the_residual_jacobian(paper_steady, scheme, steady):
    """The arranged blocks equal forward-mode AD of the whole step residual (the paper
    vehicle: cable rows written out, ship and terminal rows by AD), at a perturbed
    iterate with nonzero old rates."""
    system, ss = paper_steady
    rng = np.random.default_rng(2)
    old = dataclasses.replace(ss.state, ydot=ss.state.ydot + jnp.asarray(
        rng.normal(0.0, 0.01, ss.state.ydot.shape)))
    ctx = _step_context(system, scheme, old, jnp.asarray(0.1),
                        tj.Schedule.constant(jnp.asarray(presets.paper_deflections())))
    if steady:
        ctx = dataclasses.replace(ctx, inv_dt=jnp.zeros(()))
    sc = ss.scales
    z_sc, _ = system.terminal.scales(sc.tension_ref, sc.speed_ref)
    xy = ss.state.y / sc.y() * (1.0 + jnp.asarray(rng.normal(0.0, 0.02, ss.state.y.shape)))
    xz = ss.state.z / z_sc + jnp.asarray(rng.normal(0.0, 0.01, ss.state.z.shape))
    nb = xz.size

    def flat(v):
        y, z = from_solver_layout(v[:-(6 + nb)].reshape(-1, 6), v[-(6 + nb):])
        rhs, rhs_last = step_residual(y, z, system, scheme, ctx, sc, steady)
        return jnp.concatenate([rhs.ravel(), rhs_last])

    v = jnp.concatenate([xy[:0:-1].ravel(), xy[0], xz])
    ref = np.asarray(jax.jacfwd(flat)(v))
    got = np.asarray(step_jacobian(xy, xz, system, scheme, ctx, sc, steady).dense())
    # Row by row, relative to the row's largest entry (rows differ by orders of magnitude).
    scale = np.max(np.abs(ref), axis=1, keepdims=True)
    np.testing.assert_allclose(got / scale, ref / scale, rtol=0, atol=1e-12)

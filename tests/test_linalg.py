"""Structured block-tridiagonal solve vs dense solve; quadratic Newton convergence."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax import linalg
from towjax.simulation import _step_context
from towjax.solver import NewtonOptions, newton_solve
from towjax.system import SOLVER_LAYOUT, from_solver_layout, step_jacobian, step_residual


def random_system(rng, n_blocks=40, last=9, zero_leading=True):
    """Random well-conditioned block-tridiagonal system of the step's shape.

    Diagonal blocks are dominant, but with ``zero_leading`` their (0, 0) entries
    are zero, as in the real Jacobian, so elimination needs pivoting.
    """
    def block(shape, dominant):
        a = rng.normal(size=shape)
        if dominant:
            perm = rng.permutation(shape[0])
            a = a + 8.0 * np.eye(shape[0])[perm]
            if zero_leading:
                a[0, 0] = 0.0
        return a

    lower = np.stack([block((6, 6), False) for _ in range(n_blocks)])
    diag = np.stack([block((6, 6), True) for _ in range(n_blocks)])
    upper = np.stack([block((6, 6), False) for _ in range(n_blocks)])
    last_lower = block((last, 6), False)
    last_diag = block((last, last), True)
    return linalg.BlockTridiagonal(*(jnp.asarray(a) for a in
                                     (lower, diag, upper, last_lower, last_diag)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("last", [6, 9, 15])
def test_structured_solve_matches_dense(seed, last):
    rng = np.random.default_rng(seed)
    mat = random_system(rng, last=last)
    rhs = rng.normal(size=(40, 6))
    rhs_last = rng.normal(size=last)
    x, x_last = linalg.solve(linalg.factor(mat), jnp.asarray(rhs), jnp.asarray(rhs_last))
    dense = np.asarray(mat.dense())
    assert np.linalg.cond(dense) < 1e6
    ref = np.linalg.solve(dense, np.concatenate([rhs.ravel(), rhs_last]))
    got = np.concatenate([np.asarray(x).ravel(), np.asarray(x_last)])
    assert np.max(np.abs(got - ref)) / np.max(np.abs(ref)) < 1e-10


@pytest.mark.parametrize("last", [6, 15])
def test_apply_and_apply_transposed_match_dense(last):
    rng = np.random.default_rng(3)
    mat = random_system(rng, n_blocks=7, last=last)
    x, x_last = rng.normal(size=(7, 6)), rng.normal(size=last)
    dense = np.asarray(mat.dense())
    vec = np.concatenate([x.ravel(), x_last])
    for fn, ref in ((linalg.apply, dense @ vec), (linalg.apply_transposed, dense.T @ vec)):
        out, out_last = fn(mat, jnp.asarray(x), jnp.asarray(x_last))
        got = np.concatenate([np.asarray(out).ravel(), np.asarray(out_last)])
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


def test_pivoting_is_needed_and_done():
    a = jnp.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(linalg.inverse_pivoted(a), np.linalg.inv(np.asarray(a)))


@pytest.fixture(scope="module")
def real_step(sphere50):
    system, ss = sphere50
    scheme = tj.BoxScheme()
    # Perturb the steady state so that the step equations are not already solved.
    ship = tj.ShipMotion.constant(3.3)
    system = tj.TowSystem(system.cable, system.terminal, ship, system.water, system.current)
    ctx = _step_context(system, scheme, ss.state, jnp.asarray(0.1),
                        tj.Schedule.constant(jnp.zeros(0)))
    sc = ss.scales
    z_sc, _ = system.terminal.scales(sc.tension_ref, sc.speed_ref)

    def res(xy, xz):
        return step_residual(xy, xz, system, scheme, ctx, sc)

    def jac(xy, xz):
        return step_jacobian(xy, xz, system, scheme, ctx, sc)

    return res, jac, ss.state.y / sc.y(), ss.state.z / z_sc


def test_structured_solve_of_real_jacobian(real_step):
    res, jac, xy, xz = real_step
    mat = jac(xy, xz)
    rhs, rhs_last = res(xy, xz)
    x, x_last = linalg.solve(linalg.factor(mat), rhs, rhs_last)
    dense = np.asarray(mat.dense())
    ref = np.linalg.solve(dense, np.concatenate([np.asarray(rhs).ravel(), np.asarray(rhs_last)]))
    got = np.concatenate([np.asarray(x).ravel(), np.asarray(x_last)])
    assert np.max(np.abs(got - ref)) / np.max(np.abs(ref)) < 1e-10


def test_block_jacobian_equals_dense_jacobian(real_step):
    """The arranged AD blocks are the Jacobian of the arranged residual."""
    res, jac, xy, xz = real_step

    def flat(v):
        y, z = from_solver_layout(v[:-9].reshape(-1, 6), v[-9:])
        rhs, rhs_last = res(y, z)
        return jnp.concatenate([rhs.ravel(), rhs_last])

    blocks = jnp.concatenate([xy[:0:-1].ravel(), xy[0], xz])
    dense_ad = jax.jacfwd(flat)(blocks)
    np.testing.assert_allclose(np.asarray(jac(xy, xz).dense()), np.asarray(dense_ad),
                               atol=1e-12, rtol=1e-10)


def test_newton_converges_quadratically(real_step):
    res, jac, xy, xz = real_step
    out = newton_solve(res, jac, xy, xz,
                       NewtonOptions(tol=1e-14, max_iterations=8, reuse_jacobian=False),
                       layout=SOLVER_LAYOUT)
    h = np.asarray(out.history)
    h = h[np.isfinite(h)]
    assert bool(out.converged)
    # Quadratic: r_{k+1} <= C r_k^2 with a modest C at every iterate above round-off
    # (a linearly convergent method would give r_{k+1} / r_k^2 -> infinity), and the
    # contraction r_{k+1} / r_k improves at every iterate.
    above = h[1:] > 1e-13  # pairs whose successor is still above round-off
    assert above.sum() >= 2, h
    c = h[1:][above] / h[:-1][above] ** 2
    assert c.max() < 10.0, (h, c)
    contraction = h[1:][above] / h[:-1][above]
    assert np.all(np.diff(contraction) < 0), (h, contraction)
    assert contraction[-1] < 1e-4


def test_chord_newton_reaches_the_same_solution(real_step):
    res, jac, xy, xz = real_step
    full = newton_solve(res, jac, xy, xz, NewtonOptions(tol=1e-13, reuse_jacobian=False),
                        layout=SOLVER_LAYOUT)
    chord = newton_solve(res, jac, xy, xz, NewtonOptions(tol=1e-13, max_iterations=30),
                         layout=SOLVER_LAYOUT)
    assert bool(chord.converged) and int(chord.factorizations) <= int(full.factorizations)
    np.testing.assert_allclose(np.asarray(chord.y), np.asarray(full.y), atol=1e-11)


@pytest.mark.parametrize("last", [6, 9])
def test_transposed_solve_matches_dense(last):
    """J^T y = c with J's factor (the adjoint solve of implicit differentiation)."""
    rng = np.random.default_rng(7)
    mat = random_system(rng, n_blocks=12, last=last)
    rhs = rng.normal(size=(12, 6))
    rhs_last = rng.normal(size=last)
    y, y_last = linalg.solve_transposed(linalg.factor(mat), jnp.asarray(rhs),
                                        jnp.asarray(rhs_last))
    dense = np.asarray(mat.dense())
    ref = np.linalg.solve(dense.T, np.concatenate([rhs.ravel(), rhs_last]))
    got = np.concatenate([np.asarray(y).ravel(), np.asarray(y_last)])
    assert np.max(np.abs(got - ref)) / np.max(np.abs(ref)) < 1e-10

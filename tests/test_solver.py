"""``towjax.solver.dense_root``: the small dense Newton solve (vehicle equilibrium, trim,
calibration) with implicit derivatives, against analytic solutions; the sweep's
transposed solve ``adjoint_solve`` against a dense solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_linalg import random_system

from towjax import linalg
from towjax.solver import ADJOINT_RTOL, adjoint_solve, dense_root


def _circle_line(x, p):
    """x0^2 + x1^2 = r^2 and x1 = a x0: x0 = r / sqrt(1 + a^2), x1 = a x0."""
    r, a = p
    return jnp.stack([x[0] ** 2 + x[1] ** 2 - r**2, x[1] - a * x[0]])


def _exact(p):
    r, a = p
    x0 = r / jnp.sqrt(1.0 + a**2)
    return jnp.stack([x0, a * x0])


def _solve(p, **kw):
    return dense_root(_circle_line, jnp.array([1.0, 0.5]), p, tol=1e-14, max_iterations=30,
                      **kw)


P = jnp.array([2.0, 0.7])


def test_dense_root_solves_and_reports():
    out = _solve(P)
    np.testing.assert_allclose(out.x, _exact(P), rtol=1e-14)
    assert bool(out.converged) and 3 <= int(out.iterations) <= 10
    assert float(out.residual) <= 1e-14
    # an iteration budget too small: not converged, and said so
    short = dense_root(_circle_line, jnp.array([1.0, 0.5]), P, tol=1e-14, max_iterations=1)
    assert not bool(short.converged) and int(short.iterations) == 1


@pytest.mark.parametrize("mode", ["jacfwd", "jacrev"])
def test_dense_root_derivatives_are_the_implicit_ones(mode):
    """Forward and reverse mode equal the analytic derivative, also with an approximate
    iteration Jacobian and with damping (the derivative does not see the iterations)."""
    jac = getattr(jax, mode)
    want = jax.jacfwd(_exact)(P)
    for kw in ({}, {"max_step": 0.1},
               {"jacobian": lambda x, p: 1.3 * jax.jacfwd(_circle_line)(x, p)}):
        got = jax.jit(jac(lambda p, kw=kw: _solve(p, **kw).x))(P)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-14, err_msg=str(kw))


def test_dense_root_under_vmap():
    ps = jnp.array([[2.0, 0.7], [1.0, -0.3], [3.0, 2.0]])
    out = jax.vmap(_solve)(ps)
    np.testing.assert_allclose(out.x, jax.vmap(_exact)(ps), rtol=1e-13)
    assert np.all(np.asarray(out.converged))


def test_adjoint_solve_with_a_stale_factor_and_a_guess():
    """J^T x = b by refinement with the factor of another matrix (a run's sweep carries
    one from step to step), from zero, from a near guess, from a guess worse than zero
    (not taken) and from the solution itself (returned as it is); a factor too stale
    to contract is replaced by J's own."""
    rng = np.random.default_rng(5)
    n_blocks, last = 12, 9
    mat = random_system(rng, n_blocks=n_blocks, last=last)
    dense = np.asarray(mat.dense())
    b = rng.normal(size=dense.shape[0])
    want = np.linalg.solve(dense.T, b)

    def split(v):
        return v[:6 * n_blocks].reshape(n_blocks, 6), v[6 * n_blocks:]

    def apply_t(x):
        return jnp.concatenate([a.ravel() for a in linalg.apply_transposed(mat, *split(x))])

    def near(scale):  # mat with its entries changed by a relative ``scale``
        return jax.tree_util.tree_map(
            lambda a: a * (1.0 + scale * rng.uniform(-1, 1, size=a.shape)), mat)

    solve = jax.jit(lambda fac, guess: adjoint_solve(
        apply_t, jnp.asarray(b), fac, jnp.bool_(True), lambda: linalg.factor(mat), split,
        guess))
    stale = linalg.factor(near(1e-3))
    noise = rng.normal(size=b.shape)

    def same(f, g):
        return all(np.array_equal(a, c) for a, c in zip(
            jax.tree_util.tree_leaves(f), jax.tree_util.tree_leaves(g), strict=True))

    for guess in (np.zeros_like(b), want + 1e-4 * noise * np.abs(want).max(), 1e3 * noise):
        x, fac = solve(stale, jnp.asarray(guess))
        assert np.abs(np.asarray(x) - want).max() <= 1e-9 * np.abs(want).max()
        assert same(fac, stale)  # contracted: the stale factor is carried on
    # the solution as guess: no correction, the guess itself
    np.testing.assert_array_equal(np.asarray(solve(stale, jnp.asarray(want))[0]), want)
    assert np.abs(dense.T @ want - b).max() <= ADJOINT_RTOL * np.abs(b).max()
    # without a guess (the default), and with a factor that does not contract: J's own
    x, fac = adjoint_solve(apply_t, jnp.asarray(b), linalg.factor(near(1.0)), jnp.bool_(True),
                           lambda: linalg.factor(mat), split)
    assert np.abs(np.asarray(x) - want).max() <= 1e-9 * np.abs(want).max()
    assert same(fac, linalg.factor(mat))

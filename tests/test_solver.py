"""``towjax.solver.dense_root``: the small dense Newton solve (vehicle equilibrium, trim,
calibration) with implicit derivatives, against analytic solutions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from towjax.solver import dense_root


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

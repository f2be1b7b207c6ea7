"""The polynomial sin/cos of towjax.frames against the C library, and its derivative."""

import jax
import jax.numpy as jnp
import numpy as np

from towjax.frames import angle_trig, cable_frame, euler_matrix, sincos


def _ulps(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(a - ref) / np.spacing(np.abs(ref))


def test_sincos_within_one_ulp_of_libm():
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-20.0, 20.0, 400_001), rng.uniform(-1e3, 1e3, 100_000),
                        rng.uniform(-1e-8, 1e-8, 1000),
                        np.pi / 2 * np.arange(-40, 41), [0.0, -0.0, 1e-300, 5e-324]])
    s, c = (np.asarray(a) for a in jax.jit(sincos)(jnp.asarray(x)))
    # Relative to 1 ulp where the value is not tiny, absolute (1.2e-16) elsewhere: near
    # a multiple of pi/2 both libm and the polynomial are limited by the reduction.
    for got, ref in ((s, np.sin(x)), (c, np.cos(x))):
        big = np.abs(ref) > 1e-6
        assert _ulps(got[big], ref[big]).max() <= 1.0
        assert np.abs(got - ref).max() <= 1.2e-16 * max(1.0, np.abs(x).max() / 1e3)


def test_sincos_non_finite_and_derivative():
    s, c = sincos(jnp.asarray([np.nan, np.inf, -np.inf]))
    assert not np.any(np.isfinite(np.asarray(s))) and not np.any(np.isfinite(np.asarray(c)))
    x = jnp.linspace(-7.0, 7.0, 101)
    ds = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(x)
    dc = jax.vmap(jax.grad(lambda v: sincos(v)[1]))(x)
    np.testing.assert_allclose(np.asarray(ds), np.cos(np.asarray(x)), rtol=0, atol=2e-16)
    np.testing.assert_allclose(np.asarray(dc), -np.sin(np.asarray(x)), rtol=0, atol=2e-16)


def test_frames_use_it_consistently():
    vt, vp = jnp.asarray(0.7), jnp.asarray(-0.2)
    ct, st, cp, sp = (float(a) for a in angle_trig(vt, vp))
    np.testing.assert_allclose([ct, st, cp, sp], [np.cos(0.7), np.sin(0.7), np.cos(-0.2),
                                                  np.sin(-0.2)], rtol=0, atol=2e-16)
    D = np.asarray(cable_frame(vt, vp))
    np.testing.assert_allclose(D.T @ D, np.eye(3), atol=1e-15)
    E = np.asarray(euler_matrix(0.1, -0.3, 2.0))
    np.testing.assert_allclose(E @ E.T, np.eye(3), atol=1e-15)

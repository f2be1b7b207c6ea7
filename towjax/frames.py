"""Frames and rotations (docs/model.md: frames and unknowns).

Inertial frame: X along the initial tow direction, Y to starboard, Z down.
The cable's local frame is D(vt, vp) = Ry(vt) Rz(vp) with columns (t, n, b) in
inertial components; t is the tangent, pointing toward the ship.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax._xla import computed_once

# Minimax polynomials of sin and cos on [-pi/4, pi/4] (the coefficients of fdlibm's
# __kernel_sin and __kernel_cos, Sun Microsystems 1993), and pi/2 in three 33-bit parts
# for the range reduction (exact products k * part for |k| < 2^20).
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
_PIO2 = (1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)


def _horner(z: Array, coeffs: tuple[float, ...]) -> Array:
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = c + z * out
    return out


@jax.custom_jvp
def sincos(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x) in plain arithmetic, within 1 ulp of the C library for |x| < 1e5.

    float64 ``jnp.sin``/``jnp.cos`` are scalar library calls on XLA CPU, and XLA counts
    them as cheap, so it recomputes them in every fused consumer: in a residual
    evaluation of the cable they took more than a third of the time. These
    polynomials vectorise, and recomputing them costs little. (Range reduction by
    k pi/2 with pi/2 in three parts, then fdlibm's kernels; accurate to ~1e-16
    absolute up to |x| ~ 1e6, non-finite for non-finite x.)
    """
    k = jnp.round(x * (2.0 / np.pi))
    r = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
    z = r * r
    s = r + r * z * _horner(z, _SIN)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * _horner(z, _COS))
    q = k - 4.0 * jnp.floor(0.25 * k)  # quadrant 0..3
    sin = jnp.where(q == 0.0, s, jnp.where(q == 1.0, c, jnp.where(q == 2.0, -s, -c)))
    cos = jnp.where(q == 0.0, c, jnp.where(q == 1.0, -s, jnp.where(q == 2.0, -c, s)))
    return sin, cos


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


def _trig(vt: Array, vp: Array) -> tuple[Array, Array, Array, Array]:
    st, ct = sincos(vt)
    sp, cp = sincos(vp)
    return ct, st, cp, sp


def angle_trig(vt: Array, vp: Array) -> tuple[Array, Array, Array, Array]:
    """(cos vt, sin vt, cos vp, sin vp) of arrays of node angles, evaluated once each.

    The polynomial :func:`sincos`, stored rather than recomputed in every fused
    consumer (:func:`towjax._xla.computed_once`). For a few scalars (the frame at one
    node, the Euler angles) plain ``jnp.sin``/``jnp.cos`` are cheaper to compile.
    """
    return computed_once(_trig, vt, vp)


def cable_frame(vt: Array, vp: Array) -> Array:
    """D(vt, vp): 3x3 matrix whose columns are t, n, b in inertial components.

    vt is the in-plane angle ("theta_c", the elevation of t above the horizontal for
    a cable in the X-Z plane) and vp the out-of-plane angle ("phi_c"), both in rad.
    """
    ct, st, cp, sp = jnp.cos(vt), jnp.sin(vt), jnp.cos(vp), jnp.sin(vp)
    t = jnp.stack([ct * cp, sp, -st * cp])
    n = jnp.stack([-ct * sp, cp, st * sp])
    b = jnp.stack([st, jnp.zeros_like(st), ct])
    return jnp.stack([t, n, b], axis=-1)


def cable_rotation_vector(vp: Array, dvt: Array, dvp: Array) -> Array:
    """Local rotation vector w with dD/dx = D [w]x, for derivatives (dvt, dvp) along x.

    w = (sin vp * vt_x, cos vp * vt_x, vp_x) in local (t, n, b) components.
    """
    return jnp.stack([jnp.sin(vp) * dvt, jnp.cos(vp) * dvt, dvp])


def tangent(vt: Array, vp: Array) -> Array:
    """Unit tangent t(vt, vp) (toward the ship), inertial components; broadcasts."""
    ct, st, cp, sp = jnp.cos(vt), jnp.sin(vt), jnp.cos(vp), jnp.sin(vp)
    return jnp.stack([ct * cp, sp, -st * cp], -1)


def angles_from_tangent(t: Array) -> tuple[Array, Array]:
    """Inverse of :func:`tangent`: (vt, vp) of a unit vector t (inertial components)."""
    vp = jnp.arcsin(jnp.clip(t[1], -1.0, 1.0))
    vt = jnp.arctan2(-t[2], t[0])
    return vt, vp


def cross(a: Array, b: Array) -> Array:
    """a x b along the last axis (of length 3), broadcasting; the same as ``jnp.cross``
    in a handful of array operations instead of a few dozen scalar ones (the vehicle's
    equations take several per evaluation, and program size is compile time)."""
    a, b = jnp.broadcast_arrays(a, b)

    def roll(v, k):  # components (k, k+1, k+2) mod 3
        return jnp.concatenate([v[..., k:], v[..., :k]], axis=-1)

    return roll(a, 1) * roll(b, 2) - roll(a, 2) * roll(b, 1)


def skew(a: Array) -> Array:
    """S(a): the cross-product matrix, S(a) b = a x b."""
    z = jnp.zeros_like(a[0])
    return jnp.array([[z, -a[2], a[1]], [a[2], z, -a[0]], [-a[1], a[0], z]])


def euler_matrix(phi: Array, theta: Array, psi: Array) -> Array:
    """The paper's [E](phi, theta, psi), z-y-x Euler angles (rad): maps inertial
    components to body components, v_body = E v_inertial (E^T maps back)."""
    cf, sf, ct, st, cp, sp = (jnp.cos(phi), jnp.sin(phi), jnp.cos(theta), jnp.sin(theta),
                              jnp.cos(psi), jnp.sin(psi))
    return jnp.array([
        [ct * cp, ct * sp, -st],
        [sf * st * cp - cf * sp, cf * cp + sf * st * sp, sf * ct],
        [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
    ])


def euler_rates(angles: Array, omega: Array) -> Array:
    """Euler-angle rates (paper Eqs. 13-15) from body rates omega = (p, q, r), rad/s."""
    phi, theta = angles[0], angles[1]
    p, q, r = omega
    sf, cf, tt, ct = jnp.sin(phi), jnp.cos(phi), jnp.tan(theta), jnp.cos(theta)
    return jnp.stack([p + q * sf * tt + r * cf * tt, q * cf - r * sf, (q * sf + r * cf) / ct])

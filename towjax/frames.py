"""Frames and rotations (MODEL.md section 1).

Inertial frame: X along the initial tow direction, Y to starboard, Z down.
The cable's local frame is D(vt, vp) = Ry(vt) Rz(vp) with columns (t, n, b) in
inertial components; t is the tangent, pointing toward the ship.
"""

import jax.numpy as jnp
from jax import Array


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
    return jnp.stack([jnp.cos(vt) * jnp.cos(vp), jnp.sin(vp), -jnp.sin(vt) * jnp.cos(vp)], -1)


def angles_from_tangent(t: Array) -> tuple[Array, Array]:
    """Inverse of :func:`tangent`: (vt, vp) of a unit vector t (inertial components)."""
    vp = jnp.arcsin(jnp.clip(t[1], -1.0, 1.0))
    vt = jnp.arctan2(-t[2], t[0])
    return vt, vp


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

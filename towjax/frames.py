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

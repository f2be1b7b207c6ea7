"""Hydrodynamic and hydrostatic loads on the towed vehicle (docs/model.md: the towed vehicle).

Body axes: x forward, y starboard, z down, origin at the hull's geometric centre.
Generalised forces tau = (X, Y, Z, K, M, N) in N and N m; velocities
nu = (u, v, w, p, q, r) in m/s and rad/s. Fluid-dynamic interactions between hull
and fins are neglected (Nahon 1996). All functions are pure and differentiable
in the geometry and the coefficients.
"""

import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.frames import cross, skew
from towjax.linalg import matmul, matvec

#: Velocity scale of smooth magnitudes (m/s): keeps gradients finite at rest.
EPS_SPEED = 1e-6

# Gauss-Legendre nodes on [-1, 1] for the integrals along the hull.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def lift_slope(aspect_ratio: Array) -> Array:
    """Finite-wing lift slope CL_alpha(AR) = pi AR / (1 + sqrt(1 + (AR/2)^2)), per rad."""
    return jnp.pi * aspect_ratio / (1.0 + jnp.sqrt(1.0 + (aspect_ratio / 2.0) ** 2))


def lift_coefficient(alpha: Array, aspect_ratio: Array, effectiveness: Array,
                     stall_angle: Array) -> Array:
    """CL = eta CL_alpha alpha_s tanh(alpha / alpha_s): linear for small alpha, saturating
    smoothly (and differentiably) at the stall angle alpha_s."""
    return effectiveness * lift_slope(aspect_ratio) * stall_angle * jnp.tanh(alpha / stall_angle)


#: Spanwise Gauss-Legendre stations of a fin (see :func:`fin_load`).
_SPAN_X, _SPAN_W = np.polynomial.legendre.leggauss(4)


def fin_load(chord, span, position, normal_axis, delta, effectiveness, cd0, oswald,
             stall_angle, nu_r: Array, density) -> Array:
    """Lift and drag of one fin, or the sum over several (6-vector about the body origin).

    At a point r on the fin the local velocity through the water is
    c = nu_r(linear) + omega x r; with c_n its component along the fin normal
    (axis ``normal_axis``: 2 = z for a horizontal fin, 1 = y for a vertical one), the
    angle of attack is alpha = delta + atan2(c_n, c_x). Lift acts along (c_n, -c_x)/U
    in the (x, n) plane, drag along -(c_x, c_n)/U: a positive deflection pushes toward
    -n. The lift slope is the whole fin's (aspect ratio span/chord).

    The load is integrated over the span (strip theory, 4 Gauss points about the
    reference point ``position``; the span runs along y for a horizontal fin and
    along z for a vertical one). Without rotation this equals the single-point
    fin of docs/model.md; with rotation it adds the fin's roll (and yaw/pitch) damping, which a
    single point at y = 0 misses entirely.

    Several fins at once: every fin argument with a leading axis of fins (scalars
    broadcast), ``normal_axis`` a sequence with one axis per fin; the loads are summed
    (one vectorised evaluation, as the vehicle's equations use it).
    """
    axes = np.atleast_1d(np.asarray(normal_axis, dtype=int))
    n = axes.size
    e_n = np.eye(3)[axes][:, None, :]  # (fins, 1, 3)
    e_span = np.eye(3)[np.where(axes == 2, 1, 2)][:, None, :]
    per_fin = lambda a: jnp.broadcast_to(jnp.asarray(a, dtype=float), (n,))[:, None]  # noqa: E731
    chord, span, delta, effectiveness, cd0, oswald, stall_angle = (per_fin(a) for a in (
        chord, span, delta, effectiveness, cd0, oswald, stall_angle))
    position = jnp.broadcast_to(jnp.asarray(position, dtype=float), (n, 3))
    area = chord * span
    ar = span / chord
    points = position[:, None, :] + (0.5 * span * _SPAN_X)[..., None] * e_span  # (fins, 4, 3)
    c = nu_r[:3] + cross(nu_r[3:], points)
    cx, cn = c[..., 0], jnp.sum(c * e_n, axis=-1)
    speed2 = cx * cx + cn * cn + EPS_SPEED**2
    speed = jnp.sqrt(speed2)
    alpha = delta + jnp.arctan2(cn, cx)
    cl = lift_coefficient(alpha, ar, effectiveness, stall_angle)
    cd = cd0 + cl**2 / (jnp.pi * oswald * ar)
    q_area = 0.5 * density * speed2 * area * 0.5 * _SPAN_W  # strip areas sum to the fin's
    f_x = q_area * (cl * cn - cd * cx) / speed
    f_n = q_area * (-cl * cx - cd * cn) / speed
    force = f_x[..., None] * np.eye(3)[0] + f_n[..., None] * e_n
    return jnp.concatenate([jnp.sum(force, axis=(0, 1)),
                            jnp.sum(cross(points, force), axis=(0, 1))])


def hull_load(length, diameter, axial_cd, crossflow_cd, nu_r: Array, density) -> Array:
    """Axial drag -1/2 rho A_f Cx |u_r| u_r and cross-flow drag integrated along the hull
    (local velocity (v + x r, w - x q), drag coefficient Cdc on the diameter)."""
    area_f = jnp.pi * diameter**2 / 4.0
    u, v, w, p, q, r = nu_r
    axial = -0.5 * density * area_f * axial_cd * jnp.sqrt(u * u + EPS_SPEED**2) * u
    x = 0.5 * length * _GL_X
    wts = 0.5 * length * _GL_W
    cy, cz = v + x * r, w - x * q
    mag = jnp.sqrt(cy * cy + cz * cz + EPS_SPEED**2)
    k = 0.5 * density * diameter * crossflow_cd
    fy, fz = -k * mag * cy * wts, -k * mag * cz * wts
    del p
    return jnp.stack([axial, jnp.sum(fy), jnp.sum(fz), 0.0 * u,
                      -jnp.sum(x * fz), jnp.sum(x * fy)])


def restoring_load(weight, buoyancy, cg: Array, cb: Array, E: Array) -> Array:
    """Weight W at r_G and buoyancy B at r_B: (0, 0, W) and (0, 0, -B) rotated into body axes."""
    fw = E[:, 2] * weight  # E (0, 0, 1)
    fb = -E[:, 2] * buoyancy
    return jnp.concatenate([fw + fb, cross(cg, fw) + cross(cb, fb)])


def point_load(force_body: Array, point: Array) -> Array:
    """A force (body axes) applied at ``point``: (F, r x F)."""
    return jnp.concatenate([force_body, cross(point, force_body)])


def rigid_body_mass(mass, cg: Array, inertia_cg: Array) -> Array:
    """M_RB about the body origin for mass m, CG r_G and inertia tensor about the CG."""
    S = skew(cg)
    inertia_o = inertia_cg - mass * matmul(S, S)
    return jnp.block([[mass * jnp.eye(3), -mass * S], [mass * S, inertia_o]])


def coriolis_force(M: Array, nu: Array) -> Array:
    """C(nu) nu for a symmetric mass matrix M in Kirchhoff's form (Fossen, Theorem 3.2):
    (nu2 x a, nu2 x b + nu1 x a) with (a, b) = M nu. For M_RB this is the left side of the
    paper's Eqs. 5-10 beyond M nu_dot; for M_A (with nu_r) it carries the Munk moment.
    nu^T C(nu) nu = 0 identically."""
    ab = matvec(M, nu)
    a, b = ab[:3], ab[3:]
    nu1, nu2 = nu[:3], nu[3:]
    return jnp.concatenate([cross(nu2, a), cross(nu2, b) + cross(nu1, a)])


def coriolis_matrix(M: Array, nu: Array) -> Array:
    """C(nu) of :func:`coriolis_force` as a matrix (skew-symmetric for symmetric M)."""
    ab = matvec(M, nu)
    Sa, Sb = skew(ab[:3]), skew(ab[3:])
    return jnp.block([[jnp.zeros((3, 3)), -Sa], [-Sa, -Sb]])


def lamb_k_factors(length_over_diameter: Array) -> tuple[Array, Array, Array]:
    """Lamb's added-mass factors of a prolate spheroid: k1 (axial), k2 (transverse) and
    k' (rotation about a transverse axis), as fractions of rho Vol and of the spheroid's
    displaced moment of inertia."""
    e = jnp.sqrt(1.0 - 1.0 / length_over_diameter**2)
    log = jnp.log((1.0 + e) / (1.0 - e))
    a0 = 2.0 * (1.0 - e**2) / e**3 * (0.5 * log - e)
    b0 = 1.0 / e**2 - (1.0 - e**2) / (2.0 * e**3) * log
    k1 = a0 / (2.0 - a0)
    k2 = b0 / (2.0 - b0)
    kr = e**4 * (b0 - a0) / ((2.0 - e**2) * (2.0 * e**2 - (2.0 - e**2) * (b0 - a0)))
    return k1, k2, kr


def strip_added_mass(x: Array, weight: Array, section_lateral: Array,
                     section_vertical: Array) -> Array:
    """Added mass of a slender body by strip theory from sampled sections.

    Args:
        x: (K,) section positions along the body x axis, m.
        weight: (K,) quadrature weights (lengths), m.
        section_lateral: (K,) sectional added mass for motion along y, kg/m.
        section_vertical: (K,) sectional added mass for motion along z, kg/m.

    Returns 6x6 with sway/heave, their couplings with yaw/pitch (first moments)
    and the pitch/yaw inertias (second moments). Local velocities v + x r and
    w - x q give M_A[1,5] = +int x a_y, M_A[2,4] = -int x a_z.
    """
    M = plate_added_mass(section_lateral * weight, lateral_direction(x, 0.0))
    return M + plate_added_mass(section_vertical * weight, vertical_direction(x, 0.0))


def lateral_direction(x: Array, z: Array) -> Array:
    """Generalised direction g of sideways (y) motion of a point (x, ., z): its velocity
    v + x r - z p = g . nu, so a strip of added mass a contributes a g g^T."""
    x, z = jnp.broadcast_arrays(jnp.asarray(x, float), jnp.asarray(z, float))
    zero, one = jnp.zeros_like(x), jnp.ones_like(x)
    return jnp.stack([zero, one, zero, -z, zero, x], axis=-1)


def vertical_direction(x: Array, y: Array) -> Array:
    """Generalised direction of vertical (z) motion of a point (x, y, .): w + y p - x q."""
    x, y = jnp.broadcast_arrays(jnp.asarray(x, float), jnp.asarray(y, float))
    zero, one = jnp.zeros_like(x), jnp.ones_like(x)
    return jnp.stack([zero, zero, one, y, -x, zero], axis=-1)


def plate_added_mass(added_mass: Array, direction: Array) -> Array:
    """sum_k a_k g_k g_k^T: the 6x6 added mass of strips a_k (kg) moving along g_k."""
    a = jnp.atleast_1d(added_mass)
    g = jnp.atleast_2d(direction)
    return jnp.sum(a[:, None, None] * g[:, :, None] * g[:, None, :], axis=0)


def hull_sections(length: Array, profile: str = "cylinder") -> tuple[Array, Array, Array]:
    """Gauss-Legendre stations along the hull: x (m), weights (m), radius fraction r(x)/r_max."""
    x = 0.5 * length * _GL_X
    w = 0.5 * length * _GL_W
    if profile == "spheroid":
        frac = jnp.sqrt(jnp.clip(1.0 - (2.0 * x / length) ** 2, 0.0, 1.0))
    else:
        frac = jnp.ones_like(x)
    return x, w, frac

"""The towed cable: properties and the continuous residual F(Y, Y_s, Y_t)
(docs/model.md: cable residual).

Node unknowns Y = (T, u, v, w, vt, vp): tension (N), velocity components along the
local t, n, b axes (m/s), and the two frame angles (rad). The residual is written
once, as six scalar equations affine in Y_s and Y_t; the time schemes of
:mod:`towjax.schemes` and the segment discretisation of :mod:`towjax.system` reuse it.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax.frames import angle_trig
from towjax.water import Water

#: Velocity scale of the smooth |.| used in quadratic drag (m/s); keeps gradients
#: finite at zero relative velocity while changing the drag by < 1e-12 relative
#: at any realistic towing speed.
SMOOTH_ABS_EPS = 1e-6


def smooth_abs(x: Array, eps: float = SMOOTH_ABS_EPS) -> Array:
    """sqrt(x^2 + eps^2): a differentiable |x|."""
    return jnp.sqrt(x * x + eps * eps)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Cable:
    """A uniform, linearly elastic towed cable.

    Attributes:
        length: unstretched length L, m.
        diameter: d, m.
        mass_per_length: m, mass per unit unstretched length in air, kg/m.
        EA: axial stiffness, N (strain e = T / EA).
        Cdn: normal drag coefficient (on d).
        Cdt: tangential drag coefficient (on the wetted perimeter pi d).
        Ca_normal: normal added-mass coefficient (on rho pi d^2 / 4).
        Ca_tangential: tangential added-mass coefficient (0 in the model, docs/model.md).
        grid_ratio: ratio ds_{j+1} / ds_j of successive segment lengths, from the
            body end (node 0) toward the ship; 1 is a uniform grid, < 1 refines
            near the ship, > 1 refines near the body.
        n_segments: number of segments N (static: it sets array shapes).
    """

    length: float = 600.0
    diameter: float = 0.015
    mass_per_length: float = 2.5
    EA: float = 1.0e7
    Cdn: float = 1.5
    Cdt: float = 0.01
    Ca_normal: float = 1.0
    Ca_tangential: float = 0.0
    grid_ratio: float = 1.0
    n_segments: int = dataclasses.field(default=100, metadata=dict(static=True))

    def segment_lengths(self) -> Array:
        """Unstretched segment lengths ds_j, j = 0..N-1 (m), summing to ``length``."""
        j = jnp.arange(self.n_segments, dtype=float)
        r = jnp.asarray(self.grid_ratio, dtype=float)
        # Geometric grid; the uniform limit r -> 1 is taken exactly (the expression is
        # 0/0 there), with a where() that keeps gradients finite.
        near_one = jnp.abs(r - 1.0) < 1e-12
        r_safe = jnp.where(near_one, 2.0, r)
        w = jnp.where(near_one, 1.0, r_safe**j)
        return self.length * w / jnp.sum(w)

    def node_arclength(self) -> Array:
        """Unstretched arc length s_j of nodes j = 0..N (m); s = 0 at the body end."""
        return jnp.concatenate([jnp.zeros(1), jnp.cumsum(self.segment_lengths())])

    def area(self) -> Array:
        """Cross-section area pi d^2 / 4, m^2."""
        return jnp.pi * self.diameter**2 / 4.0

    def wet_weight(self, water: Water) -> Array:
        """w0 = (m - rho A) g, N per m of unstretched length (positive sinks)."""
        return (self.mass_per_length - water.density * self.area()) * water.gravity

    def strain(self, tension: Array) -> Array:
        """Axial strain e = T / EA."""
        return tension / self.EA


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NodeTerms:
    """What F needs at one point besides Y_s and Y_t (docs/model.md section 2).

    F is affine in (Y_s, Y_t) with coefficients that depend on Y and the current only,
    so these terms are evaluated once per node and time level and shared by the two
    segments that meet there (and, at a time level that is already known, by every
    Newton iterate of the step): the trigonometric functions of the angles are the
    costly part of a residual evaluation on a CPU. Leaves broadcast over leading axes.

    Attributes:
        velocity: (..., 3) (u, v, w), m/s.
        tension: T, N.  strain: e = T / EA.
        sin_vp, cos_vp: of the out-of-plane angle vp.
        load: (..., 3) momentum terms without rates: -w0 (row 3 of D) - hydrodynamic
            drag, N/m (local t, n, b components).
    """

    velocity: Array
    tension: Array
    strain: Array
    sin_vp: Array
    cos_vp: Array
    load: Array


def _relative_velocity(y: Array, current: Array) -> tuple[tuple, tuple]:
    """((cos vt, sin vt, cos vp, sin vp), (q_t, q_n, q_b)) at Y (..., 6) in ``current``
    (..., 3): q = D^T U_c - (u, v, w), the water's velocity relative to the cable in the
    local t, n, b axes (the columns of D, towjax.frames.cable_frame), written out: small
    products stay elementwise (no dot in the compiled loop)."""
    vel = y[..., 1:4]
    ct, st, cp, sp = angle_trig(y[..., 4], y[..., 5])
    ux, uy, uz = current[..., 0], current[..., 1], current[..., 2]
    q_t = ct * cp * ux + sp * uy - st * cp * uz - vel[..., 0]
    q_n = -ct * sp * ux + cp * uy + st * sp * uz - vel[..., 1]
    q_b = st * ux + ct * uz - vel[..., 2]
    return (ct, st, cp, sp), (q_t, q_n, q_b)


def node_terms(y: Array, current: Array, cable: Cable, water: Water) -> NodeTerms:
    """The :class:`NodeTerms` of Y = (T, u, v, w, vt, vp) (..., 6) in ``current`` (..., 3)."""
    T, vel = y[..., 0], y[..., 1:4]
    (ct, st, cp, sp), (q_t, q_n, q_b) = _relative_velocity(y, current)
    e = cable.strain(T)
    rho = water.density
    stretch = jnp.sqrt(1.0 + e)
    f_t = 0.5 * rho * jnp.pi * cable.diameter * cable.Cdt * smooth_abs(q_t) * q_t * stretch
    q_perp = jnp.sqrt(q_n**2 + q_b**2 + SMOOTH_ABS_EPS**2)
    k_n = 0.5 * rho * cable.diameter * cable.Cdn * q_perp * stretch
    w0 = cable.wet_weight(water)
    # row 3 of D: (-sin vt cos vp, sin vt sin vp, cos vt)
    load = jnp.stack([w0 * st * cp - f_t, -w0 * st * sp - k_n * q_n, -w0 * ct - k_n * q_b],
                     axis=-1)
    return NodeTerms(velocity=vel, tension=T, strain=e, sin_vp=sp, cos_vp=cp, load=load)


def residual_from_terms(terms: NodeTerms, y_s: Array, y_t: Array, cable: Cable,
                        water: Water) -> Array:
    """F (..., 6) from a point's :class:`NodeTerms` and its Y_s, Y_t (..., 6)."""
    vel, T, e, sp, cp = terms.velocity, terms.tension, terms.strain, terms.sin_vp, terms.cos_vp
    u, v, w = vel[..., 0], vel[..., 1], vel[..., 2]

    def rotation_cross(d_vt, d_vp):  # w x (u, v, w) with w = (sp d_vt, cp d_vt, d_vp)
        a, b, c = sp * d_vt, cp * d_vt, d_vp
        return b * w - c * v, c * u - a * w, a * v - b * u

    ws = rotation_cross(y_s[..., 4], y_s[..., 5])
    wt = rotation_cross(y_t[..., 4], y_t[..., 5])
    one_e = 1.0 + e
    e_t = cable.strain(y_t[..., 0])
    rho, area = water.density, cable.area()
    m = cable.mass_per_length
    m_t = m + cable.Ca_tangential * rho * area
    m_n = m + cable.Ca_normal * rho * area
    return jnp.stack([
        y_s[..., 1] + ws[0] - e_t,
        y_s[..., 2] + ws[1] - one_e * y_t[..., 5],
        y_s[..., 3] + ws[2] + one_e * cp * y_t[..., 4],
        m_t * (y_t[..., 1] + wt[0]) - y_s[..., 0] + terms.load[..., 0],
        m_n * (y_t[..., 2] + wt[1]) - T * y_s[..., 5] + terms.load[..., 1],
        m_n * (y_t[..., 3] + wt[2]) + T * cp * y_s[..., 4] + terms.load[..., 2],
    ], axis=-1)


def cable_residual(y: Array, y_s: Array, y_t: Array, current: Array, cable: Cable,
                   water: Water) -> Array:
    """The six equations F(Y, Y_s, Y_t) at one point (docs/model.md: cable residual).

    Args:
        y: (6,) Y = (T, u, v, w, vt, vp).
        y_s: (6,) derivative along unstretched arc length, per m.
        y_t: (6,) time derivative, per s.
        current: (3,) water velocity at this point, inertial components, m/s.

    Returns:
        (6,) residual: compatibility F1..F3 (1/s), then momentum F4..F6 (N/m).
        Also broadcasts over leading axes.
    """
    return residual_from_terms(node_terms(y, current, cable, water), y_s, y_t, cable, water)


def load_jacobian(y: Array, current: Array, cable: Cable, water: Water) -> Array:
    """d(load)/dY (..., 3, 6) of :func:`node_terms` at Y = (T, u, v, w, vt, vp) (..., 6)
    in ``current`` (..., 3): the weight and drag terms differentiated by hand (the step
    Jacobian's cable blocks, :func:`towjax.system.step_jacobian`). Columns: T, u, v, w,
    vt, vp; rows: the load's t, n, b components (N/m per unit of each unknown)."""
    T = y[..., 0]
    (ct, st, cp, sp), (q_t, q_n, q_b) = _relative_velocity(y, current)
    ux, uy, uz = current[..., 0], current[..., 1], current[..., 2]
    zero, one = jnp.zeros_like(T), jnp.ones_like(T)
    # d(q_t, q_n, q_b)/dY: -1 along the own velocity component, the frame's rotation
    # along the angles (tension does not enter q).
    dq_t = (zero, -one, zero, zero, -st * cp * ux - ct * cp * uz,
            -ct * sp * ux + cp * uy + st * sp * uz)
    dq_n = (zero, zero, -one, zero, st * sp * ux + ct * sp * uz,
            -ct * cp * ux - sp * uy + st * cp * uz)
    dq_b = (zero, zero, zero, -one, ct * ux - st * uz, zero)
    rho = water.density
    stretch = jnp.sqrt(1.0 + cable.strain(T))
    d_stretch = 0.5 / (stretch * cable.EA)  # d sqrt(1 + T/EA) / dT
    k_t = 0.5 * rho * jnp.pi * cable.diameter * cable.Cdt
    abs_t = smooth_abs(q_t)
    df_t = k_t * stretch * (abs_t + q_t * q_t / abs_t)  # d f_t / d q_t
    q_perp = jnp.sqrt(q_n**2 + q_b**2 + SMOOTH_ABS_EPS**2)
    c_n = 0.5 * rho * cable.diameter * cable.Cdn
    k_n = c_n * q_perp * stretch
    dk_n = [c_n * stretch * (q_n * a + q_b * b) / q_perp for a, b in zip(dq_n, dq_b, strict=True)]
    dk_n[0] = dk_n[0] + c_n * q_perp * d_stretch
    w0 = cable.wet_weight(water)
    d_t = [-df_t * a for a in dq_t]
    d_t[0] = d_t[0] - k_t * abs_t * q_t * d_stretch
    d_t[4] = d_t[4] + w0 * ct * cp
    d_t[5] = d_t[5] - w0 * st * sp
    d_n = [-b * q_n - k_n * a for a, b in zip(dq_n, dk_n, strict=True)]
    d_n[4] = d_n[4] - w0 * ct * sp
    d_n[5] = d_n[5] - w0 * st * cp
    d_b = [-b * q_b - k_n * a for a, b in zip(dq_b, dk_n, strict=True)]
    d_b[4] = d_b[4] + w0 * st
    return jnp.stack([jnp.stack(d_t, axis=-1), jnp.stack(d_n, axis=-1),
                      jnp.stack(d_b, axis=-1)], axis=-2)


def residual_slopes(terms: NodeTerms, cable: Cable, water: Water) -> tuple[Array, Array]:
    """(dF/dY_s, dF/dY_t), each (..., 6, 6), of :func:`residual_from_terms` at a point
    with ``terms``: F is affine in (Y_s, Y_t), so these depend on the point's terms only."""
    vel, T, e, sp, cp = terms.velocity, terms.tension, terms.strain, terms.sin_vp, terms.cos_vp
    u, v, w = vel[..., 0], vel[..., 1], vel[..., 2]
    zero, one = jnp.zeros_like(T), jnp.ones_like(T)
    rho, area = water.density, cable.area()
    m = cable.mass_per_length
    m_t = (m + cable.Ca_tangential * rho * area) * one
    m_n = (m + cable.Ca_normal * rho * area) * one
    one_e = 1.0 + e
    rot = sp * v - cp * u  # the b component of the rotation's cross product per d_vt
    d_s = [(zero, one, zero, zero, cp * w, -v),
           (zero, zero, one, zero, -sp * w, u),
           (zero, zero, zero, one, rot, zero),
           (-one, zero, zero, zero, zero, zero),
           (zero, zero, zero, zero, zero, -T),
           (zero, zero, zero, zero, T * cp, zero)]
    d_t = [(-one / cable.EA, zero, zero, zero, zero, zero),
           (zero, zero, zero, zero, zero, -one_e),
           (zero, zero, zero, zero, one_e * cp, zero),
           (zero, m_t, zero, zero, m_t * cp * w, -m_t * v),
           (zero, zero, m_n, zero, -m_n * sp * w, m_n * u),
           (zero, zero, zero, m_n, m_n * rot, zero)]

    def matrix(rows):
        return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)

    return matrix(d_s), matrix(d_t)


def residual_state_jacobian(terms: NodeTerms, load_jac: Array, y_s: Array, y_t: Array,
                            cable: Cable, water: Water) -> Array:
    """dF/dY (..., 6, 6) of :func:`residual_from_terms` through the point's own terms,
    at fixed (Y_s, Y_t); ``load_jac`` is :func:`load_jacobian` at the point."""
    vel, T, e, sp, cp = terms.velocity, terms.tension, terms.strain, terms.sin_vp, terms.cos_vp
    u, v, w = vel[..., 0], vel[..., 1], vel[..., 2]
    zero = jnp.zeros_like(T)
    rho, area = water.density, cable.area()
    m = cable.mass_per_length
    m_t = m + cable.Ca_tangential * rho * area
    m_n = m + cable.Ca_normal * rho * area
    s4, s5, t4, t5 = y_s[..., 4], y_s[..., 5], y_t[..., 4], y_t[..., 5]
    ea = cable.EA
    # Columns T, u, v, w, vt, vp; sin/cos of vp vary along vp only (d sp = cp, d cp = -sp).
    rows = [
        (zero, zero, -s5, cp * s4, zero, -sp * s4 * w),
        (-t5 / ea, s5, zero, -sp * s4, zero, -cp * s4 * w),
        (cp * t4 / ea, -cp * s4, sp * s4, zero, zero,
         s4 * (cp * v + sp * u) - (1.0 + e) * sp * t4),
        (zero, zero, -m_t * t5, m_t * cp * t4, zero, -m_t * sp * t4 * w),
        (-s5, m_n * t5, zero, -m_n * sp * t4, zero, -m_n * cp * t4 * w),
        (cp * s4, -m_n * cp * t4, m_n * sp * t4, zero, zero,
         m_n * t4 * (cp * v + sp * u) - T * sp * s4),
    ]
    own = jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)
    return own + jnp.concatenate([jnp.zeros_like(load_jac), load_jac], axis=-2)

"""The towed cable: properties and the continuous residual F(Y, Y_s, Y_t) (MODEL.md section 2).

Node unknowns Y = (T, u, v, w, vt, vp): tension (N), velocity components along the
local t, n, b axes (m/s), and the two frame angles (rad). The residual is written
once, as six scalar equations affine in Y_s and Y_t; the time schemes of
:mod:`towjax.schemes` and the segment discretisation of :mod:`towjax.system` reuse it.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax.frames import cable_frame, cable_rotation_vector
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
        Ca_tangential: tangential added-mass coefficient (MODEL.md: 0).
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


def cable_residual(y: Array, y_s: Array, y_t: Array, current: Array, cable: Cable,
                   water: Water) -> Array:
    """The six equations F(Y, Y_s, Y_t) of MODEL.md section 2 at one point.

    Args:
        y: (6,) Y = (T, u, v, w, vt, vp).
        y_s: (6,) derivative along unstretched arc length, per m.
        y_t: (6,) time derivative, per s.
        current: (3,) water velocity at this point, inertial components, m/s.

    Returns:
        (6,) residual: compatibility F1..F3 (1/s), then momentum F4..F6 (N/m).
    """
    T, vt, vp = y[0], y[4], y[5]
    vel = y[1:4]
    D = cable_frame(vt, vp)
    e = cable.strain(T)
    e_t = cable.strain(y_t[0])
    w_s = cable_rotation_vector(vp, y_s[4], y_s[5])
    w_t = cable_rotation_vector(vp, y_t[4], y_t[5])

    compat = y_s[1:4] + jnp.cross(w_s, vel) - jnp.stack(
        [e_t, (1.0 + e) * y_t[5], -(1.0 + e) * jnp.cos(vp) * y_t[4]])

    accel = y_t[1:4] + jnp.cross(w_t, vel)
    rho, area = water.density, cable.area()
    m = cable.mass_per_length
    mass = jnp.stack([m + cable.Ca_tangential * rho * area,
                      m + cable.Ca_normal * rho * area,
                      m + cable.Ca_normal * rho * area])
    w0 = cable.wet_weight(water)
    q = D.T @ current - vel
    stretch = jnp.sqrt(1.0 + e)
    f_t = 0.5 * rho * jnp.pi * cable.diameter * cable.Cdt * smooth_abs(q[0]) * q[0] * stretch
    q_perp = jnp.sqrt(q[1] ** 2 + q[2] ** 2 + SMOOTH_ABS_EPS**2)
    f_nb = 0.5 * rho * cable.diameter * cable.Cdn * q_perp * q[1:3] * stretch
    tension_force = jnp.stack([y_s[0], T * y_s[5], -T * jnp.cos(vp) * y_s[4]])
    momentum = (mass * accel - tension_force - w0 * D[2, :]
                - jnp.concatenate([f_t[None], f_nb]))
    return jnp.concatenate([compat, momentum])

"""Terminals: what hangs on the cable's node 0 (docs/model.md: boundary conditions and terminals).

A terminal contributes ``n_unknowns`` unknowns Z (with rates Zdot), three
**coupling** equations (velocity of the cable end = velocity of the attachment
point, imposed at the new time level) and ``n_unknowns`` **dynamics** equations,
affine in Zdot, which the time scheme evaluates exactly like the cable's
equations. The cable, the Newton solver and the scan know nothing else about it;
the 6-DOF vehicle is one more class with the same methods.

Methods every terminal provides:

- ``n_unknowns`` (static int)
- ``coupling(y0, z) -> (3,)``: cable-end velocity minus attachment velocity (inertial, m/s)
- ``dynamics(y0, z, zdot, current, inputs, water) -> (n_unknowns,)``
- ``scales(tension_ref, speed_ref) -> (z_scale, dynamics_scale)``: magnitudes that
  make unknowns and equations O(1) for the Newton solve
- ``steady_end(ship_velocity, current, inputs, water) -> (T0, vt0, vp0, z)``: the
  cable-end values and Z in steady towing (docs/model.md: steady state)
- ``body_position(z, r0) -> (3,)``: position of the body's reference point given the
  cable-end position r0
- ``rate_terms(zdot, water) -> (n_unknowns,)``: the part of ``dynamics`` that holds
  the rates (optional; without it, the derivative of ``dynamics`` along ``zdot``)
- ``prepared(water)``: the same terminal with its derived, parameter-only properties
  evaluated and stored (a vehicle's mass matrices); runs and steady solves use this
  once instead of recomputing them at every residual evaluation (optional; a
  terminal without it is used as is)
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax.cable import smooth_abs
from towjax.frames import angles_from_tangent, cable_frame, tangent
from towjax.water import Water


def _cable_pull(y0: Array) -> Array:
    """Force of the cable on the body, F_T = +T_0 t_0 (inertial, N)."""
    return y0[0] * tangent(y0[4], y0[5])


def _cable_end_velocity(y0: Array) -> Array:
    """Velocity of node 0 in inertial components, D_0 (u, v, w)_0 (m/s)."""
    return jnp.sum(cable_frame(y0[4], y0[5]) * y0[1:4], axis=1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointBody:
    """A towed point body (translation only): WHOI Cable's/MoorDyn's buoy or point.

    Unknowns Z = body velocity (3, inertial, m/s). Dynamics:
    (mass + Ca rho Vol) dV/dt = T_0 t_0 + (0, 0, (mass - rho Vol) g) + 1/2 rho Cd A |V_r| V_r,
    with V_r = U_c - V the water velocity relative to the body (fluid acceleration of
    an unsteady current is neglected: currents in towjax vary slowly).

    Attributes:
        mass: kg (in air).
        volume: displaced volume, m^3.
        added_mass_coeff: Ca, added mass = Ca rho volume (0.5 for a sphere).
        drag_coeff: Cd on ``ref_area``.
        ref_area: drag reference area, m^2.
    """

    mass: float = 530.0
    volume: float = 4.0 / 3.0 * jnp.pi * 0.4**3
    added_mass_coeff: float = 0.5
    drag_coeff: float = 0.5
    ref_area: float = jnp.pi * 0.4**2

    n_unknowns = 3

    def prepared(self, water: Water) -> "PointBody":
        """Itself (nothing derived to store; see :meth:`towjax.vehicle.Vehicle.prepared`)."""
        del water
        return self

    def wet_weight(self, water: Water) -> Array:
        """(mass - rho Vol) g, N, positive sinks."""
        return (self.mass - water.density * self.volume) * water.gravity

    def _external_force(self, velocity: Array, current: Array, water: Water) -> Array:
        v_r = current - velocity
        speed = jnp.sqrt(jnp.sum(v_r**2) + 1e-12)
        drag = 0.5 * water.density * self.drag_coeff * self.ref_area * speed * v_r
        return drag + jnp.array([0.0, 0.0, 1.0]) * self.wet_weight(water)

    def coupling(self, y0: Array, z: Array) -> Array:
        return _cable_end_velocity(y0) - z

    def dynamics(self, y0: Array, z: Array, zdot: Array, current: Array, inputs: Array,
                 water: Water) -> Array:
        del inputs
        inertia = self.mass + self.added_mass_coeff * water.density * self.volume
        return inertia * zdot - _cable_pull(y0) - self._external_force(z, current, water)

    def rate_terms(self, zdot: Array, water: Water) -> Array:
        """The part of :meth:`dynamics` that holds the rates: (mass + added mass) dV/dt."""
        return (self.mass + self.added_mass_coeff * water.density * self.volume) * zdot

    def scales(self, tension_ref: Array, speed_ref: Array) -> tuple[Array, Array]:
        return jnp.full(3, speed_ref), jnp.full(3, 1.0 / tension_ref)

    def steady_end(self, ship_velocity: Array, current: Array, inputs: Array, water: Water
                   ) -> tuple[Array, Array, Array, Array]:
        del inputs
        # 0 = T0 t0 + F_ext: the cable must pull against weight and drag.
        pull = -self._external_force(ship_velocity, current, water)
        tension = jnp.sqrt(jnp.sum(pull**2))
        vt, vp = angles_from_tangent(pull / tension)
        return tension, vt, vp, ship_velocity

    def body_position(self, z: Array, r0: Array) -> Array:
        del z
        return r0

    def measure(self, z: Array, r0: Array) -> Array:
        """(depth m, pitch rad = 0): a point body has no attitude."""
        return jnp.stack([r0[2], 0.0 * r0[2]])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Anchor:
    """A fixed end (an anchor or clamp): node 0 does not move. No unknowns.

    For a steady solve the cable-end tension and angles are given (a mooring line
    solved from its anchor); ``velocity`` may prescribe a constant end velocity.

    Attributes:
        tension: T_0 for the steady solve, N.
        elevation: vt_0 for the steady solve, rad.
        azimuth: vp_0 for the steady solve, rad.
        velocity: (3,) velocity of the end, inertial, m/s (default at rest).
    """

    tension: float = 1000.0
    elevation: float = 0.0
    azimuth: float = 0.0
    velocity: Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))

    n_unknowns = 0

    def prepared(self, water: Water) -> "Anchor":
        """Itself (nothing derived to store)."""
        del water
        return self

    def coupling(self, y0: Array, z: Array) -> Array:
        del z
        return _cable_end_velocity(y0) - self.velocity

    def dynamics(self, y0, z, zdot, current, inputs, water) -> Array:
        return jnp.zeros(0)

    def rate_terms(self, zdot: Array, water: Water) -> Array:
        return jnp.zeros(0)

    def scales(self, tension_ref: Array, speed_ref: Array) -> tuple[Array, Array]:
        return jnp.zeros(0), jnp.zeros(0)

    def steady_end(self, ship_velocity, current, inputs, water):
        T = jnp.asarray(self.tension, dtype=float)
        return T, jnp.asarray(self.elevation, float), jnp.asarray(self.azimuth, float), \
            jnp.zeros(0)

    def body_position(self, z: Array, r0: Array) -> Array:
        return r0


__all__ = ["Anchor", "PointBody", "smooth_abs"]

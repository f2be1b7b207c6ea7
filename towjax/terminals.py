"""Terminals: what hangs on the cable's node 0 (docs/model.md: boundary conditions and terminals).

A terminal contributes ``n_unknowns`` unknowns Z (with rates Zdot), three
**coupling** equations (velocity of the cable end = velocity of the attachment
point, imposed at the new time level) and ``n_unknowns`` **dynamics** equations,
affine in Zdot, which the time scheme evaluates exactly like the cable's
equations. The cable, the Newton solver and the scan know nothing else about it;
the 6-DOF vehicle is one more class with the same methods.

Every terminal subclasses :class:`AbstractTerminal`, which names the methods the
step equations, the steady state, the controller and the results call (abstract:
``coupling``, ``dynamics``, ``scales``, ``steady_end``, ``body_position``; with
defaults: ``rate_terms``, ``prepared``, ``attitude``, ``measure``, ``describe``,
``control_names``, ``check``). :class:`PointBody` and :class:`Anchor` are here, the
6-DOF :class:`~towjax.vehicle.Vehicle` in :mod:`towjax.vehicle`.
"""

import abc
import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
from jax import Array

from towjax.cable import smooth_abs
from towjax.checks import as_scalar, check_array, check_finite_leaves, check_number, is_traced
from towjax.frames import angles_from_tangent, cable_frame, tangent
from towjax.water import Water


class AbstractTerminal(abc.ABC):
    """What hangs on the cable's node 0 (docs/model.md: boundary conditions and terminals).

    A terminal is a frozen dataclass registered as a PyTree (numbers as leaves) with
    ``n_unknowns`` (a static int, a class attribute) unknowns Z and these methods;
    ``y0`` is the cable's node-0 unknowns (T, u, v, w, vt, vp), ``r0`` its position
    (inertial, m), ``current`` the water velocity there (m/s), ``inputs`` the
    terminal's inputs (rad; :attr:`control_names` order).
    """

    n_unknowns: ClassVar[int]

    @abc.abstractmethod
    def coupling(self, y0: Array, z: Array) -> Array:
        """(3,) cable-end velocity minus the attachment point's (inertial, m/s)."""

    @abc.abstractmethod
    def dynamics(self, y0: Array, z: Array, zdot: Array, current: Array, inputs: Array,
                 water: Water) -> Array:
        """(n_unknowns,) the equations of Z, affine in ``zdot``."""

    @abc.abstractmethod
    def scales(self, tension_ref: Array, speed_ref: Array) -> tuple[Array, Array]:
        """(z_scale, dynamics_scale), each (n_unknowns,): magnitudes that make the
        unknowns and equations O(1) for the Newton solve."""

    @abc.abstractmethod
    def steady_end(self, ship_velocity: Array, current: Array, inputs: Array, water: Water
                   ) -> tuple[Array, Array, Array, Array]:
        """(T0 N, vt0 rad, vp0 rad, z) of steady towing (docs/model.md: steady state)."""

    @abc.abstractmethod
    def body_position(self, z: Array, r0: Array) -> Array:
        """(3,) position of the body's reference point (inertial, m)."""

    def rate_terms(self, zdot: Array, water: Water) -> Array | None:
        """The part of :meth:`dynamics` that holds the rates, or None (the default):
        the step equations then take the derivative of ``dynamics`` along ``zdot``."""
        del zdot, water
        return None

    def prepared(self, water: Water) -> "AbstractTerminal":
        """The terminal with its parameter-only properties evaluated and stored (a
        vehicle's mass matrices), used once per run or steady solve; the default is
        the terminal itself."""
        del water
        return self

    @property
    def control_names(self) -> tuple[str, ...]:
        """Names of the inputs, in order (a vehicle's movable fins); none by default."""
        return ()

    def attitude(self, z: Array) -> Array:
        """(3,) roll, pitch, yaw of the body (rad); zeros for a terminal without one."""
        return jnp.zeros(3, dtype=jnp.result_type(z, float))

    def measure(self, z: Array, r0: Array) -> Array:
        """What a depth and attitude controller sees: (depth of the body m, pitch rad)."""
        return jnp.stack([self.body_position(z, r0)[2], self.attitude(z)[1]])

    def describe(self, z: Array, inputs: Array) -> dict[str, Array]:
        """Named outputs for results and summaries (a vehicle's attitude and
        deflections, deg), broadcasting over leading axes of ``z`` and ``inputs``;
        none by default."""
        del z, inputs
        return {}

    def check(self, prefix: str = "body", water: Water | None = None) -> None:
        """ConfigError naming the first invalid value (``prefix.field``); values that are
        JAX tracers are skipped. ``water``, when given, allows the checks that need it
        (a vehicle's total mass matrix). The default: every numeric leaf finite."""
        del water
        check_finite_leaves(self, prefix)


def _cable_pull(y0: Array) -> Array:
    """Force of the cable on the body, F_T = +T_0 t_0 (inertial, N)."""
    return y0[0] * tangent(y0[4], y0[5])


def _cable_end_velocity(y0: Array) -> Array:
    """Velocity of node 0 in inertial components, D_0 (u, v, w)_0 (m/s)."""
    return jnp.sum(cable_frame(y0[4], y0[5]) * y0[1:4], axis=1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointBody(AbstractTerminal):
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

    def check(self, prefix: str = "body", water: Water | None = None) -> None:
        """mass > 0 (kg); volume (m^3), added_mass_coeff, drag_coeff, ref_area (m^2) >= 0."""
        check_number(f"{prefix}.mass", self.mass, minimum=0.0, strict=True)
        for name in ("volume", "added_mass_coeff", "drag_coeff", "ref_area"):
            check_number(f"{prefix}.{name}", getattr(self, name), minimum=0.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Anchor(AbstractTerminal):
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

    def check(self, prefix: str = "body", water: Water | None = None) -> None:
        """tension > 0 (N); elevation and azimuth finite (named in degrees,
        ``body.elevation_deg``); velocity (3,) finite (m/s)."""
        check_number(f"{prefix}.tension", self.tension, minimum=0.0, strict=True)
        for name in ("elevation", "azimuth"):
            value = getattr(self, name)
            if not is_traced(value):
                value = math.degrees(as_scalar(f"{prefix}.{name}_deg", value))
            check_number(f"{prefix}.{name}_deg", value)
        check_array(f"{prefix}.velocity", self.velocity, shape=(3,))


__all__ = ["AbstractTerminal", "Anchor", "PointBody", "smooth_abs"]

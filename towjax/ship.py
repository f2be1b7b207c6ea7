"""Ship motion: the tow point's velocity S(t) as a function of time (MODEL.md section 4).

Speed and heading are schedules over knots, interpolated linearly or with a
cosine blend (C1-smooth, for convergence studies); both are held constant
outside their knots. A constant-rate turn is a linear heading ramp.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax.schedules import interpolate


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ShipMotion:
    """The ship's tow point: speed and heading schedules in the horizontal plane.

    Attributes:
        speed_times: (K,) knot times of the speed schedule, s, increasing.
        speeds: (K,) tow-point speed at those times, m/s.
        heading_times: (H,) knot times of the heading schedule, s, increasing.
        headings: (H,) heading (rad, from +X toward +Y, i.e. clockwise seen from
            above with Z down) at those times.
        start_position: (3,) tow point position at t = 0, m (Z = 0 at the surface).
        shape: "linear" or "cosine" interpolation between knots (static).
    """

    speed_times: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    speeds: Array = dataclasses.field(default_factory=lambda: jnp.full(1, 3.14))
    heading_times: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    headings: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    start_position: Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))
    shape: str = dataclasses.field(default="linear", metadata=dict(static=True))

    @classmethod
    def constant(cls, speed: float, heading: float = 0.0) -> "ShipMotion":
        """Straight tow at constant speed (m/s) and heading (rad)."""
        return cls(speeds=jnp.full(1, float(speed)), headings=jnp.full(1, float(heading)))

    @classmethod
    def turn(cls, speed: float, turn_rate: float, start: float = 0.0, end: float = 1e9,
             heading: float = 0.0) -> "ShipMotion":
        """Constant speed with a constant-rate turn (rad/s, positive to starboard)
        between ``start`` and ``end`` (s)."""
        return cls(speeds=jnp.full(1, float(speed)),
                   heading_times=jnp.array([start, end], dtype=float),
                   headings=jnp.array([heading, heading + turn_rate * (end - start)]))

    def speed(self, t: Array) -> Array:
        return interpolate(t, self.speed_times, self.speeds, self.shape)

    def heading(self, t: Array) -> Array:
        return interpolate(t, self.heading_times, self.headings, self.shape)

    def velocity(self, t: Array) -> Array:
        """S(t): tow-point velocity, inertial (X, Y, Z-down) components, m/s."""
        u, psi = self.speed(t), self.heading(t)
        return jnp.stack([u * jnp.cos(psi), u * jnp.sin(psi), 0.0 * u])

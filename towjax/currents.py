"""Current models: water velocity U_c(X, t) in inertial components (m/s).

Any PyTree with a method ``velocity(position, time) -> (3,) array`` can be used as a
current; towjax evaluates it at the node positions of the previous time level
(MODEL.md section 4), so depth-dependent currents keep the Jacobian banded.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class UniformCurrent:
    """The same current everywhere and at all times.

    Attributes:
        velocity_xyz: (3,) current velocity, inertial (X, Y, Z-down) components, m/s.
    """

    velocity_xyz: Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m) and ``time`` (s)."""
        del time
        return jnp.broadcast_to(jnp.asarray(self.velocity_xyz, dtype=float), position.shape)

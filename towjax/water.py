"""Properties of the water the system moves in."""

import dataclasses

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Water:
    """Sea water.

    Attributes:
        density: rho, kg/m^3 (sea water 1025).
        gravity: g, m/s^2.
    """

    density: float = 1025.0
    gravity: float = 9.81

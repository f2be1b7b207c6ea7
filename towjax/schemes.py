"""Time schemes applied to the same residual (docs/model.md: discretisation).

A scheme says at which time levels the (affine-in-rates) equations are evaluated,
with what weights, and what time derivative to use there. Both schemes below are
implicit and second order; both are applied to the cable *and* to the terminal's
(body's) equations, so the coupled step is consistent.

- :class:`BoxScheme` -- Burgess's centred box scheme (the paper's Eq. 21): the
  average of F over the two time levels with Y_t = (Y^{i+1} - Y^i) / dt. For the
  body's ODEs this is the trapezoid rule. No numerical damping.
- :class:`GeneralizedAlpha` -- the generalized-alpha method for first-order systems
  (Jansen, Whiting & Hulbert 2000). Rates Ydot are carried with the state:
  Y^{i+1} = Y^i + dt Ydot^i + gamma dt (Ydot^{i+1} - Ydot^i), and F is evaluated
  with Y at level i + alpha_f and Ydot at level i + alpha_m. The spectral radius at
  infinite frequency, rho_inf in [0, 1], sets how hard unresolved modes are
  damped (1: none, like the box scheme; 0: annihilated in one step).

A steady solve uses the same residual with Y^i = Y^{i+1}, Ydot^i = 0 and 1/dt = 0.
"""

import dataclasses

import jax
from jax import Array

from towjax.errors import ConfigError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BoxScheme:
    """Burgess's box scheme (trapezoid rule in time). The paper's method."""

    name: str = dataclasses.field(default="box", metadata=dict(static=True))

    def time_offsets(self) -> tuple[float, ...]:
        """Fractions of dt, from t^i, of the time levels where equations are evaluated."""
        return (0.0, 1.0)

    def weights(self) -> tuple[float, ...]:
        return (0.5, 0.5)

    def known_levels(self) -> tuple[bool, ...]:
        """Which evaluation levels do not depend on the new level (their terms are
        evaluated once per step, not at every Newton iterate)."""
        return (True, False)

    def levels(self, y_old: Array, ydot_old: Array, y_new: Array, inv_dt: Array
               ) -> tuple[tuple[Array, ...], Array]:
        """(Y at each evaluation level, the time derivative used at all levels)."""
        del ydot_old
        return (y_old, y_new), (y_new - y_old) * inv_dt

    def new_rate(self, y_old: Array, ydot_old: Array, y_new: Array, inv_dt: Array) -> Array:
        """Ydot^{i+1}, carried for the predictor of the next step."""
        del ydot_old
        return (y_new - y_old) * inv_dt


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GeneralizedAlpha:
    """Generalized-alpha for first-order systems with spectral radius ``rho_inf``."""

    rho_inf: float = dataclasses.field(default=0.5, metadata=dict(static=True))
    name: str = dataclasses.field(default="generalized_alpha", metadata=dict(static=True))

    def __post_init__(self):
        if not 0.0 <= float(self.rho_inf) <= 1.0:
            raise ConfigError("rho_inf", self.rho_inf, "must lie in [0, 1]")

    @property
    def alpha_m(self) -> float:
        return (3.0 - self.rho_inf) / (2.0 * (1.0 + self.rho_inf))

    @property
    def alpha_f(self) -> float:
        return 1.0 / (1.0 + self.rho_inf)

    @property
    def gamma(self) -> float:
        return 0.5 + self.alpha_m - self.alpha_f

    def time_offsets(self) -> tuple[float, ...]:
        return (self.alpha_f,)

    def weights(self) -> tuple[float, ...]:
        return (1.0,)

    def known_levels(self) -> tuple[bool, ...]:
        return (False,)

    def levels(self, y_old: Array, ydot_old: Array, y_new: Array, inv_dt: Array
               ) -> tuple[tuple[Array, ...], Array]:
        y_f = y_old + self.alpha_f * (y_new - y_old)
        ydot_m = ydot_old + (self.alpha_m / self.gamma) * ((y_new - y_old) * inv_dt - ydot_old)
        return (y_f,), ydot_m

    def new_rate(self, y_old: Array, ydot_old: Array, y_new: Array, inv_dt: Array) -> Array:
        return ydot_old + ((y_new - y_old) * inv_dt - ydot_old) / self.gamma


Scheme = BoxScheme | GeneralizedAlpha

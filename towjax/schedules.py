"""Time schedules: values given at knots, interpolated linearly or by a cosine blend.

Used for the ship's speed and heading (:mod:`towjax.ship`) and for terminal inputs
such as control-surface deflections (:class:`Schedule`).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.checks import as_array, is_traced


def interpolate(t: Array, knots: Array, values: Array, shape: str = "linear") -> Array:
    """Value at time t between knots (constant outside); ``values`` is (K,) or (K, n).

    ``shape`` "cosine" blends with (1 - cos(pi tau)) / 2: C1-smooth, for studies that
    need smooth forcing (time-convergence tests).
    """
    knots = jnp.atleast_1d(jnp.asarray(knots, dtype=float))
    values = jnp.asarray(values, dtype=float)
    if values.ndim == 0:
        values = values[None]
    if knots.shape[0] == 1:
        return values[0] + 0.0 * t
    k = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    t0, t1 = knots[k], knots[k + 1]
    tau = jnp.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    if shape == "cosine":
        tau = 0.5 * (1.0 - jnp.cos(jnp.pi * tau))
    return values[k] + tau * (values[k + 1] - values[k])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Schedule:
    """Vector inputs as a function of time (e.g. fin deflections in rad).

    Attributes:
        times: (K,) knot times, s, increasing.
        values: (K, n) values at the knots.
        shape: (static) "linear" or "cosine".
    """

    times: Array
    values: Array
    shape: str = dataclasses.field(default="linear", metadata=dict(static=True))

    @classmethod
    def constant(cls, values) -> "Schedule":
        if is_traced(values):
            v = jnp.atleast_1d(jnp.asarray(values, dtype=float))
            return cls(times=jnp.zeros(1), values=v[None, :])
        # concrete: transfers, no small programs of eager operations
        return cls(times=as_array([0.0]), values=as_array(np.atleast_1d(
            np.asarray(values, dtype=float))[None, :]))

    def at(self, t: Array) -> Array:
        return interpolate(t, self.times, self.values, self.shape)


def as_schedule(inputs) -> Schedule:
    """None -> no inputs; an array -> constant; a Schedule (or any PyTree with ``at``) as is."""
    if inputs is None:
        return Schedule.constant(np.zeros(0))
    if isinstance(inputs, jax.Array | np.ndarray | list | tuple | float | int):
        return Schedule.constant(inputs)
    return inputs  # a Schedule, or any PyTree with at(t)

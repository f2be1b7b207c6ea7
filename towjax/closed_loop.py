"""Closed-loop control inside the simulation's scan (the paper's flow chart, steps 3-9).

After every step the simulation measures the solved state (``terminal.measure``:
depth and pitch), and a :class:`ControlLoop` turns the commands at that time into
the deflections of the next step. Before ``start_time`` the trim deflections are
held and the controller's memory follows the measurements, so that dE is right
at switch-on.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax import controller as ctl


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SineDepthCommand:
    """h_d = h0 + A0 sin(2 pi t / T0) for t >= start (h0 before), theta_d = pitch (paper Eq. 22).

    Attributes: h0 (m), amplitude (m), period (s), start (s), pitch (rad).
    """

    h0: float = 253.6
    amplitude: float = 10.0
    period: float = 600.0
    start: float = 300.0
    pitch: float = 0.0

    def at(self, t: Array) -> Array:
        depth = self.h0 + jnp.where(t >= self.start,
                                    self.amplitude * jnp.sin(2 * jnp.pi * t / self.period), 0.0)
        return jnp.stack([depth, self.pitch + 0.0 * t])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControlLoop:
    """A controller (fuzzy or PID parameters), its commands and its switch-on time (s)."""

    params: object
    commands: object
    start_time: float = 300.0

    def init(self, u0: Array, meas0: Array, t0: Array):
        return ctl.init_state(self.params, u0, meas0), u0

    def update(self, state, t: Array, dt: Array, meas: Array):
        cmd = self.commands.at(t)
        new, u = ctl.step(self.params, state, t, dt, cmd, meas)
        active = t >= self.start_time - 1e-9
        hold = ctl.init_state(self.params, state.delta_trim, meas)
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, hold)
        return new, jnp.where(active, u, state.delta_trim)

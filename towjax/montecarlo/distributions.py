"""What varies between Monte Carlo scenarios: distributions of single parameters
(:class:`Uniform`, :class:`Normal`, :class:`Fixed`), of the random current
(:class:`CurrentDistribution`), the scenario as a whole (:class:`ScenarioDistribution`,
parameters named by path: :mod:`towjax.paths`), and the draws (:func:`draw`).

Scenario i is a function of ``jax.random.fold_in(key, i)`` only."""

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax import paths
from towjax.currents import GaussMarkovCurrent, SumCurrent
from towjax.errors import ConfigError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high) (in the unit of the parameter it draws)."""

    low: Any = 0.0
    high: Any = 1.0

    def sample(self, key: Array) -> Array:
        return self.low + (self.high - self.low) * jax.random.uniform(key, (), dtype=float)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Normal:
    """Gaussian with the given mean and standard deviation (unit of the parameter)."""

    mean: Any = 0.0
    std: Any = 1.0

    def sample(self, key: Array) -> Array:
        return self.mean + self.std * jax.random.normal(key, (), dtype=float)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fixed:
    """Always ``value`` (a parameter held fixed; it is still listed with the samples)."""

    value: Any = 0.0

    def sample(self, key: Array) -> Array:
        del key
        return jnp.asarray(self.value, dtype=float)


def _fixed(v: float):
    return dataclasses.field(default_factory=lambda: Fixed(v))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CurrentDistribution:
    """A random Gauss-Markov current (:class:`~towjax.currents.GaussMarkovCurrent`).

    Each scenario draws the statistics of its current (the attributes below, each a
    distribution: :class:`Uniform`, :class:`Normal`, :class:`Fixed`), then one
    realisation of the speed and direction processes with its own key, on a grid of
    ``grid_dt`` over the run. The defaults are the documented default distribution of
    the paper scenario (docs/monte-carlo.md): a mean speed uniform on 0-0.5 m/s toward
    a direction uniform over all directions, fluctuating by 0.05 m/s (correlation time
    300 s) and 10 deg (600 s).

    Attributes:
        mean_speed: m/s. speed_sigma: stationary standard deviation, m/s.
        speed_tau: correlation time, s.
        mean_direction: direction the water flows toward, rad from +X (the initial
            tow direction) toward +Y. direction_sigma: rad. direction_tau: s.
        profile: optional depth model shaping the current in depth
            (:func:`~towjax.currents.profile_factor`; None: uniform in depth). A
            profile needs ``steady_passes`` > 1 in :func:`montecarlo`.
        base: optional deterministic current added to the random one (None: none).
        grid_dt: spacing of the realisation's time grid, s (static).
        speed_limits: (low, high) bounds of the speed process, m/s (static; default
            (0, inf): the speed stays >= 0, the direction process alone turns the flow;
            None: Gaussian, may reverse).
        stationary_start: start both processes from their stationary distribution
            (static; False: at their means).
    """

    mean_speed: Any = dataclasses.field(default_factory=lambda: Uniform(0.0, 0.5))
    mean_direction: Any = dataclasses.field(default_factory=lambda: Uniform(-math.pi, math.pi))
    speed_sigma: Any = _fixed(0.05)
    speed_tau: Any = _fixed(300.0)
    direction_sigma: Any = _fixed(math.radians(10.0))
    direction_tau: Any = _fixed(600.0)
    profile: Any = None
    base: Any = None
    grid_dt: float = dataclasses.field(default=5.0, metadata=dict(static=True))
    speed_limits: tuple[float, float] | None = dataclasses.field(
        default=(0.0, math.inf), metadata=dict(static=True))
    stationary_start: bool = dataclasses.field(default=True, metadata=dict(static=True))

    #: Parameter names (with units) of the drawn statistics, in :meth:`sample`'s order.
    NAMES = (("mean_speed", "current.mean_speed_m_s"),
             ("speed_sigma", "current.speed_sigma_m_s"),
             ("speed_tau", "current.speed_tau_s"),
             ("mean_direction", "current.mean_direction_rad"),
             ("direction_sigma", "current.direction_sigma_rad"),
             ("direction_tau", "current.direction_tau_s"))

    def sample(self, key: Array) -> dict[str, Array]:
        """The statistics of one scenario's current, ``{name: value}`` (traceable)."""
        keys = jax.random.split(key, len(self.NAMES))
        return {name: getattr(self, attr).sample(k)
                for (attr, name), k in zip(self.NAMES, keys, strict=True)}

    def realise(self, theta: Mapping[str, Array], key: Array, t_end: float):
        """One realisation on [0, t_end] (s) with the statistics in ``theta`` (traceable)."""
        end = math.ceil(float(t_end) / self.grid_dt - 1e-9) * self.grid_dt
        v = {attr: theta[name] for attr, name in self.NAMES}
        current = GaussMarkovCurrent.sample(
            key, t_end=end, dt=self.grid_dt, mean_speed=v["mean_speed"],
            speed_sigma=v["speed_sigma"], speed_tau=v["speed_tau"],
            mean_direction=v["mean_direction"], direction_sigma=v["direction_sigma"],
            direction_tau=v["direction_tau"], speed_limits=self.speed_limits,
            profile=self.profile, stationary_start=self.stationary_start)
        return current if self.base is None else SumCurrent((self.base, current))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ScenarioDistribution:
    """What varies from scenario to scenario.

    Attributes:
        current: a :class:`CurrentDistribution` (None: every scenario keeps the
            system's own current).
        parameters: ``{path: distribution}``: any leaf of the system or the loop, by
            path into ``{"system": system, "loop": loop}`` (attribute names joined by
            dots, ``[i]`` for a tuple item or an array element), e.g.
            ``"system.terminal.mass"`` (kg), ``"system.terminal.cg[0]"`` (m),
            ``"system.ship.speeds"`` (m/s; a scalar fills every knot of the speed
            schedule), ``"loop.commands.amplitude"`` (m), ``"loop.commands.period"`` (s).
    """

    current: Any = dataclasses.field(default_factory=CurrentDistribution)
    parameters: dict = dataclasses.field(default_factory=dict)

    def sample(self, key: Array) -> dict[str, Array]:
        """One scenario's parameters, ``{name: scalar}`` (traceable, ``vmap``-able)."""
        k_cur, k_par = jax.random.split(key)
        out = {} if self.current is None else dict(self.current.sample(k_cur))
        names = sorted(self.parameters)
        if names:
            for name, k in zip(names, jax.random.split(k_par, len(names)), strict=True):
                out[name] = self.parameters[name].sample(k)
        return out


def default_distribution() -> ScenarioDistribution:
    """The default distribution of the paper scenario: the random current of
    :class:`CurrentDistribution`'s defaults, nothing else varied (docs/monte-carlo.md)."""
    return ScenarioDistribution(current=CurrentDistribution())


# ----------------------------------------------------------------- paths

def check_path(path: str) -> None:
    """A drawn parameter's path names a leaf of the system or of the loop."""
    if paths.parse(path)[0] not in ("system", "loop"):
        raise ConfigError("parameter path", path, 'must start with "system." or "loop."')


def scenario(system, loop, distribution: ScenarioDistribution, theta: Mapping[str, Array],
             key: Array, t_end: float):
    """The system and loop of one scenario: the drawn parameters ``theta`` written at their
    paths, the current realised with ``key`` over [0, ``t_end``] s (traceable)."""
    tree = paths.assign({"system": system, "loop": loop},
                        {path: theta[path] for path in sorted(distribution.parameters)},
                        broadcast=True)
    system, loop = tree["system"], tree["loop"]
    if distribution.current is not None:
        system = dataclasses.replace(system, current=distribution.current.realise(
            theta, key, t_end))
    return system, loop


@jax.jit
def _sample_all(distribution: ScenarioDistribution, keys: Array) -> dict[str, Array]:
    return jax.vmap(distribution.sample)(keys)


def draw(distribution: ScenarioDistribution, key: Array | int, n: int
         ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The parameters of ``n`` scenarios and their current keys (host arrays).

    Scenario i uses ``k_i = jax.random.fold_in(key, i)`` (so it does not depend on n);
    its parameters come from the first key of ``jax.random.split(k_i)``, its current
    realisation from the second. Returns ``(thetas, current_keys)``: ``{name: (n,)}``
    and (n, 2) uint32 keys.
    """
    key = jax.random.PRNGKey(int(key)) if isinstance(key, int | np.integer) else key
    k_all = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n, dtype=jnp.uint32))
    pairs = jax.vmap(jax.random.split)(k_all)
    thetas = _sample_all(distribution, pairs[:, 0])
    return ({k: np.asarray(v, dtype=float) for k, v in thetas.items()},
            np.asarray(pairs[:, 1]))

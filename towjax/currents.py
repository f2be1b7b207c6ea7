"""Current models: water velocity U_c(X, t) in inertial components (m/s).

A current is an :class:`AbstractCurrent`: a PyTree with ``velocity(position, time) ->
(3,) array`` and ``check(prefix)`` (its own ConfigErrors). towjax evaluates it at the
node positions of the previous time level (docs/model.md: boundary conditions and
terminals), so depth-dependent currents keep the Jacobian banded.

Frames and units: inertial X (initial tow direction), Y (starboard), Z down, so the
depth is z = position[2] (m, 0 at the surface); time in s; velocities in m/s. The
models here are horizontal: their Z component is 0 (except :class:`UniformCurrent`,
which takes any (3,) vector). A direction angle is the direction the water flows
*toward*, in rad from +X toward +Y (like the ship's heading).

Depth profiles (steady):

- :class:`UniformCurrent`: the same everywhere.
- :class:`LinearShearCurrent`: U(z) = U_0 + G min(max(z, 0), z_lim).
- :class:`PowerLawCurrent`: U(z) = U_0 ((H - z) / H)^(1/p), 0 at and below the seabed
  z = H (DNV-RP-C205 section 4.1.3 with p = 7 for a tidal current).
- :class:`TabulatedCurrent`: linear interpolation in depth between given points.

Time-varying:

- :class:`GaussMarkovCurrent`: speed and direction first-order Gauss-Markov
  processes (Fossen 2011, section 8.3), realised on a time grid by
  :meth:`GaussMarkovCurrent.sample`, optionally shaped in depth by a profile.
- :class:`SinusoidalCurrent`: a sum of harmonic components (tides, internal-wave-like
  oscillations) on top of an optional base current.
- :class:`SumCurrent`: the sum of any currents.

The depth ``profile`` of the time-varying models is any of the depth models, used
through :func:`profile_factor`: the projection of U(z) on its surface value,
U(z) . U(0) / |U(0)|^2 (1 at the surface; the profile's own magnitude and direction
are not used, only its shape along its surface direction).

docs/currents-and-manoeuvres.md has the equations, parameters and references.
"""

import abc
import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax.checks import (
    as_plain,
    as_scalar,
    atleast_1d,
    check_array,
    check_finite_leaves,
    check_number,
    is_traced,
    validate_gauss_markov,
)
from towjax.errors import ConfigError

__all__ = [
    "AbstractCurrent",
    "GaussMarkovCurrent",
    "LinearShearCurrent",
    "PowerLawCurrent",
    "SinusoidalCurrent",
    "SumCurrent",
    "TabulatedCurrent",
    "UniformCurrent",
    "gauss_markov_path",
    "profile_factor",
]


class AbstractCurrent(abc.ABC):
    """A current model: a frozen dataclass registered as a PyTree, with the water
    velocity U_c(X, t) (inertial, m/s) and its own checks."""

    @abc.abstractmethod
    def velocity(self, position: Array, time: Array) -> Array:
        """(3,) water velocity at ``position`` (3,) (inertial, m, Z down) and ``time`` (s)."""

    def check(self, prefix: str = "current") -> None:
        """ConfigError naming the first invalid value (``prefix.field``, the ``[current]``
        keys); values that are JAX tracers are skipped. The default: every numeric
        leaf finite."""
        check_finite_leaves(self, prefix)


def _check_current(current: Any, prefix: str) -> None:
    if not isinstance(current, AbstractCurrent):
        raise ConfigError(f"{prefix}.type", type(current).__name__,
                          "must be a current model (a subclass of "
                          "towjax.currents.AbstractCurrent)")
    current.check(prefix)


def _check_profile(profile: Any, prefix: str) -> None:
    if profile is None:
        return
    if not isinstance(profile, DEPTH_PROFILES):
        raise ConfigError(f"{prefix}.type", type(profile).__name__,
                          "a depth profile must be a uniform, shear, power_law or table "
                          "current")
    profile.check(prefix)


def _horizontal(uv: Array, position: Array) -> Array:
    """(2,) horizontal velocity -> (3,) with Z = 0, in the dtype of ``position``."""
    uv = jnp.asarray(uv, dtype=float)
    return jnp.concatenate([uv, jnp.zeros((1,), dtype=uv.dtype)]) + 0.0 * position


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class UniformCurrent(AbstractCurrent):
    """The same current everywhere and at all times.

    Attributes:
        velocity_xyz: (3,) current velocity, inertial (X, Y, Z-down) components, m/s.
    """

    velocity_xyz: Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m) and ``time`` (s)."""
        del time
        return jnp.broadcast_to(jnp.asarray(self.velocity_xyz, dtype=float), position.shape)

    def check(self, prefix: str = "current") -> None:
        """velocity (3,) finite (m/s)."""
        check_array(f"{prefix}.velocity", self.velocity_xyz, shape=(3,))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LinearShearCurrent(AbstractCurrent):
    """A current varying linearly with depth down to ``depth_limit``, constant below.

    U(z) = surface_velocity + shear * min(max(z, 0), depth_limit); above the surface
    (z < 0) the surface value. A wind-driven current that vanishes at depth d0
    (DNV-RP-C205 Eq. 4.1.3) is ``shear = -surface_velocity / d0, depth_limit = d0``.

    Attributes:
        surface_velocity: (2,) horizontal current (X, Y) at z = 0, m/s.
        shear: (2,) dU/dz, (m/s) per m of depth, i.e. 1/s.
        depth_limit: depth below which the current is constant, m (> 0; inf: none).
    """

    surface_velocity: Array = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    shear: Array = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    depth_limit: float = math.inf

    def horizontal(self, depth: Array) -> Array:
        """(2,) horizontal velocity (m/s) at depth ``depth`` (m, Z down)."""
        z = jnp.clip(depth, 0.0, self.depth_limit)
        return jnp.asarray(self.surface_velocity, dtype=float) + \
            jnp.asarray(self.shear, dtype=float) * z

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m); independent of ``time``."""
        del time
        return _horizontal(self.horizontal(position[2]), position)

    def check(self, prefix: str = "current") -> None:
        """surface_velocity, shear (2,) finite; depth_limit > 0 (m; inf allowed)."""
        check_array(f"{prefix}.surface_velocity", self.surface_velocity, shape=(2,))
        check_array(f"{prefix}.shear", self.shear, shape=(2,))
        limit = self.depth_limit
        if not is_traced(limit):
            v = as_scalar(f"{prefix}.depth_limit", limit)
            if math.isnan(v) or not v > 0.0:
                raise ConfigError(f"{prefix}.depth_limit", limit,
                                  "must be a number > 0 (m; inf for no limit)")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PowerLawCurrent(AbstractCurrent):
    """A power-law (boundary-layer) profile over a seabed at depth H.

    U(z) = surface_velocity ((H - z) / H)^(1 / exponent) for 0 <= z < H; the surface
    value for z < 0 and 0 for z >= H. exponent = 7 is the 1/7 law of tidal currents
    (DNV-RP-C205 section 4.1.3; Faltinsen 1990, section 1.3). The derivative is
    infinite at the seabed; it is computed with a safe branch (0 there).

    Attributes:
        surface_velocity: (2,) horizontal current (X, Y) at z = 0, m/s.
        seabed_depth: H, water depth, m (> 0).
        exponent: p (> 0); the profile is ((H - z) / H)^(1/p).
    """

    surface_velocity: Array = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    seabed_depth: float = 1000.0
    exponent: float = 7.0

    def factor(self, depth: Array) -> Array:
        """((H - z)/H)^(1/p), clipped to [0, 1] (1 above the surface, 0 below the seabed)."""
        base = jnp.clip((self.seabed_depth - depth) / self.seabed_depth, 0.0, 1.0)
        positive = base > 0.0
        safe = jnp.where(positive, base, 1.0)
        return jnp.where(positive, safe ** (1.0 / self.exponent), 0.0)

    def horizontal(self, depth: Array) -> Array:
        """(2,) horizontal velocity (m/s) at depth ``depth`` (m, Z down)."""
        return jnp.asarray(self.surface_velocity, dtype=float) * self.factor(depth)

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m); independent of ``time``."""
        del time
        return _horizontal(self.horizontal(position[2]), position)

    def check(self, prefix: str = "current") -> None:
        """surface_velocity (2,) finite; seabed_depth > 0 (m); exponent > 0."""
        check_array(f"{prefix}.surface_velocity", self.surface_velocity, shape=(2,))
        check_number(f"{prefix}.seabed_depth", self.seabed_depth, minimum=0.0, strict=True)
        check_number(f"{prefix}.exponent", self.exponent, minimum=0.0, strict=True)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TabulatedCurrent(AbstractCurrent):
    """A measured profile (e.g. an ADCP cast): velocities at given depths.

    Linear interpolation in depth between the points, constant (the end values)
    above the first and below the last depth.

    Attributes:
        depths: (K,) depths, m (Z down), strictly increasing.
        velocities: (K, 2) horizontal current (X, Y) at those depths, m/s.
    """

    depths: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    velocities: Array = dataclasses.field(default_factory=lambda: jnp.zeros((1, 2)))

    def horizontal(self, depth: Array) -> Array:
        """(2,) horizontal velocity (m/s) at depth ``depth`` (m, Z down)."""
        d = jnp.atleast_1d(jnp.asarray(self.depths, dtype=float))
        v = jnp.asarray(self.velocities, dtype=float).reshape(d.shape[0], 2)
        if d.shape[0] == 1:
            return v[0] + 0.0 * depth
        return jax.vmap(lambda col: jnp.interp(depth, d, col), in_axes=1)(v)

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m); independent of ``time``."""
        del time
        return _horizontal(self.horizontal(position[2]), position)

    def check(self, prefix: str = "current") -> None:
        """depths (K,) finite and strictly increasing; velocities (K, 2) finite."""
        d = check_array(f"{prefix}.depths", atleast_1d(self.depths), shape=(None,),
                        increasing=True)
        v = check_array(f"{prefix}.velocities", self.velocities, shape=(None, 2))
        if d is not None and v is not None and v.shape[0] != d.shape[0]:
            raise ConfigError(f"{prefix}.velocities", as_plain(v),
                              f"needs one [ux, uy] row per depth ({d.shape[0]}), got "
                              f"{v.shape[0]}")


def profile_factor(profile: Any, depth: Array) -> Array:
    """Shape factor of a depth profile: U(z) . U(0) / |U(0)|^2 (1 at the surface).

    ``profile`` is None (factor 1), a depth model with ``horizontal(depth)``
    (:class:`LinearShearCurrent`, :class:`PowerLawCurrent`, :class:`TabulatedCurrent`)
    or any current (its horizontal velocity at (0, 0, z), t = 0, is used). A profile
    with zero surface velocity gives a factor 0.
    """
    if profile is None:
        return jnp.ones_like(jnp.asarray(depth, dtype=float))
    if hasattr(profile, "horizontal"):
        u, u0 = profile.horizontal(depth), profile.horizontal(jnp.zeros_like(depth))
    else:
        z = jnp.asarray(depth, dtype=float)
        u = profile.velocity(jnp.stack([0.0 * z, 0.0 * z, z]), jnp.zeros(()))[:2]
        u0 = profile.velocity(jnp.zeros(3), jnp.zeros(()))[:2]
    n0 = jnp.sum(u0 * u0)
    safe = jnp.where(n0 > 0.0, n0, 1.0)
    return jnp.where(n0 > 0.0, jnp.sum(u * u0) / safe, 0.0)


def _on_grid(t: Array, dt: Array, values: Array) -> Array:
    """Linear interpolation of ``values`` (M,) given at t_k = k dt; constant outside."""
    m = values.shape[0]
    if m == 1:
        return values[0] + 0.0 * t
    x = jnp.clip(t / dt, 0.0, m - 1.0)
    k = jnp.clip(jnp.floor(x), 0, m - 2).astype(int)
    frac = x - k
    return values[k] + frac * (values[k + 1] - values[k])


def gauss_markov_path(key: Array, n: int, h: float, mean: Any, sigma: Any, tau: Any,
                      limits: tuple[float, float] | None = None,
                      stationary_start: bool = True) -> Array:
    """A first-order Gauss-Markov process on n points spaced h (s) apart.

    dx/dt + (x - mean) / tau = w (Fossen 2011, section 8.3, about the mean) with
    white noise w scaled so that the stationary standard deviation is ``sigma``;
    the exact discretisation is

        x_{k+1} = mean + phi (x_k - mean) + sigma sqrt(1 - phi^2) n_k,
        phi = exp(-h / tau),  n_k ~ N(0, 1) independent,

    an AR(1) process with lag-j autocorrelation phi^j = exp(-j h / tau).

    Args:
        key: ``jax.random`` key (the realisation is a function of it only).
        n: number of points (static).
        h: spacing, s.
        mean, sigma, tau: mean, stationary standard deviation (>= 0) and
            correlation time (s, > 0); numbers or traced scalars.
        limits: optional (lower, upper) bounds; the state is clipped after every
            update (Fossen's saturation; it alters the statistics near the bounds).
        stationary_start: x_0 drawn from N(mean, sigma^2) (a stationary sample);
            False: x_0 = mean.

    Returns:
        (n,) samples.
    """
    mean = jnp.asarray(mean, dtype=float)
    sigma = jnp.asarray(sigma, dtype=float)
    phi = jnp.exp(-h / jnp.asarray(tau, dtype=float))
    gain = sigma * jnp.sqrt(-jnp.expm1(-2.0 * h / jnp.asarray(tau, dtype=float)))
    noise = jax.random.normal(key, (n,), dtype=float)

    def clip(x):
        return x if limits is None else jnp.clip(x, limits[0], limits[1])

    x0 = clip(mean + (sigma * noise[0] if stationary_start else 0.0 * noise[0]))

    def update(x, e):
        x = clip(mean + phi * (x - mean) + gain * e)
        return x, x

    _, xs = lax.scan(update, x0, noise[1:])
    return jnp.concatenate([x0[None], xs])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GaussMarkovCurrent(AbstractCurrent):
    """A slowly varying current: speed and direction Gauss-Markov processes.

    U_c(z, t) = f(z) V(t) (cos beta(t), sin beta(t), 0), with V and beta first-order
    Gauss-Markov processes realised on the grid t_k = k dt (k = 0..M-1) and
    interpolated linearly in time (held constant after the last point), and f(z)
    the shape factor of ``profile`` (:func:`profile_factor`; 1 without a profile).
    Build one with :meth:`sample`.

    Attributes:
        dt: grid spacing, s.
        speeds: (M,) current speed V_k at t_k, m/s.
        directions: (M,) direction beta_k the water flows toward, rad from +X toward +Y.
        profile: optional depth model (None: uniform in depth).
    """

    dt: float = 1.0
    speeds: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    directions: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    profile: Any = None

    @classmethod
    def sample(cls, key: Array, *, t_end: float, dt: float, mean_speed: Any,
               speed_sigma: Any, speed_tau: Any, mean_direction: Any = 0.0,
               direction_sigma: Any = 0.0, direction_tau: Any = 1.0,
               speed_limits: tuple[float, float] | None = None, profile: Any = None,
               stationary_start: bool = True) -> "GaussMarkovCurrent":
        """A realisation on [0, t_end] (:func:`gauss_markov_path` for each process).

        Traceable and ``vmap``-able over ``key`` (and the statistics): the grid size
        M = round(t_end / dt) + 1 is fixed by the Python floats ``t_end`` and ``dt``.
        Concrete arguments are checked first
        (:func:`~towjax.checks.validate_gauss_markov`, a ``ConfigError`` naming
        ``current.<argument>``).

        Args:
            key: ``jax.random`` key; split into one key for the speed and one for
                the direction (same key -> the same realisation).
            t_end: end of the grid, s; dt: its spacing, s.
            mean_speed (m/s), speed_sigma (m/s, >= 0), speed_tau (s, > 0): the speed
                process.
            mean_direction (rad), direction_sigma (rad, >= 0), direction_tau (s, > 0):
                the direction process.
            speed_limits: optional (V_min, V_max), m/s; without them the speed is
                Gaussian and may become negative (flow reversed).
            profile: optional depth model shaping the current in depth.
            stationary_start: start both processes from their stationary
                distribution (True) or at their means.
        """
        validate_gauss_markov(t_end=t_end, dt=dt, mean_speed=mean_speed,
                              speed_sigma=speed_sigma, speed_tau=speed_tau,
                              mean_direction=mean_direction, direction_sigma=direction_sigma,
                              direction_tau=direction_tau, speed_limits=speed_limits)
        t_end, dt = float(t_end), float(dt)
        n = int(round(t_end / dt)) + 1
        k_speed, k_dir = jax.random.split(key)
        speeds = gauss_markov_path(k_speed, n, dt, mean_speed, speed_sigma, speed_tau,
                                   limits=speed_limits, stationary_start=stationary_start)
        dirs = gauss_markov_path(k_dir, n, dt, mean_direction, direction_sigma,
                                 direction_tau, stationary_start=stationary_start)
        return cls(dt=jnp.asarray(dt), speeds=speeds, directions=dirs, profile=profile)

    @property
    def times(self) -> Array:
        """(M,) grid times t_k = k dt, s."""
        return jnp.arange(jnp.shape(self.speeds)[-1]) * self.dt

    def speed(self, time: Array) -> Array:
        """V(t), m/s (at the surface)."""
        return _on_grid(time, self.dt, jnp.asarray(self.speeds, dtype=float))

    def direction(self, time: Array) -> Array:
        """beta(t), rad."""
        return _on_grid(time, self.dt, jnp.asarray(self.directions, dtype=float))

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m) and ``time`` (s)."""
        v, beta = self.speed(time), self.direction(time)
        uv = v * profile_factor(self.profile, position[2]) * jnp.stack([jnp.cos(beta),
                                                                        jnp.sin(beta)])
        return _horizontal(uv, position)

    def check(self, prefix: str = "current") -> None:
        """dt > 0 (s); speeds, directions (M,) finite and of equal length;
        profile (``current.profile``) a valid depth model or None."""
        check_number(f"{prefix}.dt_s", self.dt, minimum=0.0, strict=True)
        s = check_array(f"{prefix}.speeds", self.speeds, shape=(None,))
        b = check_array(f"{prefix}.directions", self.directions, shape=(None,))
        if s is not None and b is not None and s.shape != b.shape:
            raise ConfigError(f"{prefix}.directions", as_plain(b),
                              f"must have as many entries as {prefix}.speeds ({s.shape[0]})")
        _check_profile(self.profile, f"{prefix}.profile")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SinusoidalCurrent(AbstractCurrent):
    """Harmonic components (tidal constituents, internal-wave-like oscillations).

    U_c(X, t) = U_base(X, t) + f(z) sum_i a_i cos(2 pi t / T_i + phi_i), with a_i the
    (2,) horizontal amplitude of component i and f(z) the shape factor of
    ``profile`` (:func:`profile_factor`; 1 without one). The base current is not
    shaped by the profile.

    Attributes:
        amplitudes: (n, 2) amplitudes a_i (X, Y), m/s.
        periods: (n,) periods T_i, s (> 0).
        phases: (n,) phases phi_i, rad.
        base: optional current added to the oscillation (None: none).
        profile: optional depth model of the oscillating part.
    """

    amplitudes: Array = dataclasses.field(default_factory=lambda: jnp.zeros((1, 2)))
    periods: Array = dataclasses.field(default_factory=lambda: jnp.ones(1))
    phases: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    base: Any = None
    profile: Any = None

    def oscillation(self, time: Array) -> Array:
        """(2,) sum_i a_i cos(2 pi t / T_i + phi_i) (surface value), m/s."""
        amp = jnp.asarray(self.amplitudes, dtype=float).reshape(-1, 2)
        arg = 2.0 * jnp.pi * time / jnp.asarray(self.periods, dtype=float) \
            + jnp.asarray(self.phases, dtype=float)
        return jnp.sum(amp * jnp.cos(arg)[:, None], axis=0)

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m) and ``time`` (s)."""
        uv = self.oscillation(time) * profile_factor(self.profile, position[2])
        out = _horizontal(uv, position)
        if self.base is not None:
            out = out + self.base.velocity(position, time)
        return out

    def check(self, prefix: str = "current") -> None:
        """amplitudes (n, 2), periods (n,) > 0 (s), phases (n,) finite; base
        (``current.base``) and profile valid."""
        a = check_array(f"{prefix}.amplitudes", self.amplitudes, shape=(None, 2))
        p = check_array(f"{prefix}.periods_s", atleast_1d(self.periods),
                        shape=(None,))
        f = check_array(f"{prefix}.phases_deg", atleast_1d(self.phases), shape=(None,))
        if p is not None and np.any(p <= 0.0):
            raise ConfigError(f"{prefix}.periods_s", as_plain(p), "every period must be > 0 (s)")
        for name, arr in (("periods_s", p), ("phases_deg", f)):
            if a is not None and arr is not None and arr.shape[0] != a.shape[0]:
                raise ConfigError(f"{prefix}.{name}", as_plain(arr),
                                  f"needs one entry per row of {prefix}.amplitudes "
                                  f"({a.shape[0]}), got {arr.shape[0]}")
        if self.base is not None:
            self.base.check(f"{prefix}.base")
        _check_profile(self.profile, f"{prefix}.profile")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SumCurrent(AbstractCurrent):
    """The sum of several currents (e.g. a tidal profile plus a wind-driven layer).

    Attributes:
        components: tuple of currents (each with ``velocity(position, time)``).
    """

    components: tuple = ()

    def velocity(self, position: Array, time: Array) -> Array:
        """Water velocity (m/s) at ``position`` (m) and ``time`` (s)."""
        out = jnp.zeros_like(jnp.asarray(position, dtype=float))
        for c in self.components:
            out = out + c.velocity(position, time)
        return out

    def check(self, prefix: str = "current") -> None:
        """each component (``current.components[i]``)."""
        for i, c in enumerate(self.components):
            _check_current(c, f"{prefix}.components[{i}]")


#: The steady depth models a time-varying current's ``profile`` may be.
DEPTH_PROFILES = (UniformCurrent, LinearShearCurrent, PowerLawCurrent, TabulatedCurrent)

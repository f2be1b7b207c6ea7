"""Ship motion: the tow point's velocity S(t) as a function of time (docs/model.md:
boundary conditions and terminals).

A ship model is an :class:`AbstractShip`: a PyTree with ``velocity(t) -> (3,)``
(inertial X, Y, Z-down components, m/s), an attribute ``start_position`` (3,) (m, tow
point at t = 0) and ``check(prefix)`` (its own ConfigErrors, with the names of the
``[ship]`` TOML keys); the simulator integrates the tow-point position from the
velocity (trapezoid rule), so only the velocity is needed.

- :class:`ShipMotion`: speed and heading schedules over knots, interpolated
  linearly or with a cosine blend (C1-smooth, for convergence studies); both are
  held constant outside their knots. A constant-rate turn is a linear heading ramp.
  Manoeuvres built as schedules: :meth:`ShipMotion.constant`, :meth:`ShipMotion.turn`,
  :meth:`ShipMotion.turn_by` (radius and heading change), :meth:`ShipMotion.zigzag`
  (a kinematic zig-zag), :meth:`ShipMotion.speed_change`.
- :class:`WaypointPath`: a track through waypoints with a first-order, turn-rate
  limited heading response toward the line-of-sight bearing, precomputed on a time
  grid by :meth:`WaypointPath.build`.
- :class:`Heave` and :class:`HeavingShip`: vertical motion of the tow point (a sum
  of sinusoids, or a sample of a Pierson-Moskowitz / JONSWAP spectrum), added to
  any ship model's Z velocity.

Headings are in rad from +X toward +Y (clockwise seen from above with Z down: a
positive turn is to starboard). docs/currents-and-manoeuvres.md has the equations.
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
    as_array,
    as_plain,
    atleast_1d,
    check_array,
    check_finite_leaves,
    check_number,
)
from towjax.errors import ConfigError
from towjax.schedules import interpolate

__all__ = [
    "AbstractShip",
    "Heave",
    "HeavingShip",
    "ShipMotion",
    "WaypointPath",
    "jonswap_spectrum",
    "pierson_moskowitz_spectrum",
    "with_heave",
]


class AbstractShip(abc.ABC):
    """A ship model: a frozen dataclass registered as a PyTree, with the tow point's
    velocity S(t) and its own checks. Subclasses have a ``start_position`` (3,) (m)."""

    @abc.abstractmethod
    def velocity(self, t: Array) -> Array:
        """(3,) tow-point velocity at time ``t`` (s): inertial X, Y, Z down, m/s."""

    def check(self, prefix: str = "ship") -> None:
        """ConfigError naming the first invalid value (``prefix.field``); values that are
        JAX tracers are skipped. The default: every numeric leaf finite."""
        check_finite_leaves(self, prefix)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ShipMotion(AbstractShip):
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

    speed_times: Array = dataclasses.field(default_factory=lambda: as_array([0.0]))
    speeds: Array = dataclasses.field(default_factory=lambda: as_array([3.14]))
    heading_times: Array = dataclasses.field(default_factory=lambda: as_array([0.0]))
    headings: Array = dataclasses.field(default_factory=lambda: as_array([0.0]))
    start_position: Array = dataclasses.field(default_factory=lambda: as_array(np.zeros(3)))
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

    @classmethod
    def turn_by(cls, speed: float, radius: float, heading_change: float, start: float = 0.0,
                heading: float = 0.0, shape: str = "linear") -> "ShipMotion":
        """A turn of radius ``radius`` (m) through ``heading_change`` (rad, positive to
        starboard) beginning at ``start`` (s), at constant speed (m/s).

        The heading rate is speed / radius for a duration |heading_change| radius /
        speed; before and after, the ship goes straight. With ``shape = "cosine"`` the
        heading ramp is a cosine blend over the same duration (the mean rate is
        speed / radius, the peak rate pi/2 times that; the track is then not an
        exact circular arc).
        """
        speed, radius, change = float(speed), float(radius), float(heading_change)
        if not (math.isfinite(radius) and radius > 0.0):
            raise ValueError(f"turn radius must be a finite number > 0 (m), got {radius}")
        if not speed > 0.0:
            raise ValueError(f"turn_by needs a speed > 0 (m/s), got {speed}")
        duration = abs(change) * radius / speed
        if duration == 0.0:
            return cls.constant(speed, heading)
        return cls(speeds=jnp.full(1, speed),
                   heading_times=jnp.array([start, start + duration], dtype=float),
                   headings=jnp.array([heading, heading + change], dtype=float), shape=shape)

    @classmethod
    def zigzag(cls, speed: float, heading_amplitude: float, turn_rate: float, n_legs: int,
               leg_duration: float, start: float = 0.0, heading: float = 0.0,
               shape: str = "linear") -> "ShipMotion":
        """A kinematic zig-zag: the heading alternates between heading +/- amplitude.

        From ``start`` (s) the heading turns at ``turn_rate`` (rad/s, > 0) to
        heading + heading_amplitude (rad; negative: first to port), holds it, and at
        start + leg_duration turns to heading - heading_amplitude, and so on for
        ``n_legs`` legs; at start + n_legs leg_duration it turns back to ``heading``
        and goes straight on. Each leg lasts ``leg_duration`` (s, turn included; at
        least 2 |amplitude| / turn_rate). A heading schedule with 4 knots per leg;
        the IMO zig-zag test's rudder reversal at a heading deviation is replaced by
        this prescribed heading.
        """
        amp, rate, leg = float(heading_amplitude), float(turn_rate), float(leg_duration)
        n_legs = int(n_legs)
        if n_legs < 1:
            raise ValueError(f"zigzag needs n_legs >= 1, got {n_legs}")
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"zigzag turn_rate must be a finite number > 0 (rad/s), got {rate}")
        if not leg >= 2.0 * abs(amp) / rate:
            raise ValueError(f"zigzag leg_duration = {leg} s is shorter than the reversal "
                             f"turn 2 |amplitude| / turn_rate = {2 * abs(amp) / rate:.4g} s")
        times, values = [float(start)], [float(heading)]
        sign = 1.0
        for k in range(n_legs):
            t0 = start + k * leg
            change = abs(amp) if k == 0 else 2.0 * abs(amp)
            if k > 0:
                times.append(t0)
                values.append(heading - sign * amp)
            times.append(t0 + change / rate)
            values.append(heading + sign * amp)
            sign = -sign
        t_end = start + n_legs * leg
        times += [t_end, t_end + abs(amp) / rate]
        values += [heading - sign * amp, float(heading)]
        t = np.asarray(times)
        keep = np.concatenate([[True], np.diff(t) > 0.0])  # legs without a hold
        return cls(speeds=jnp.full(1, float(speed)), heading_times=jnp.asarray(t[keep]),
                   headings=jnp.asarray(np.asarray(values)[keep]), shape=shape)

    @classmethod
    def speed_change(cls, speed_from: float, speed_to: float, start: float, duration: float,
                     heading: float = 0.0, shape: str = "linear") -> "ShipMotion":
        """Straight tow changing speed from ``speed_from`` to ``speed_to`` (m/s) over
        ``duration`` (s, > 0) from ``start`` (s); a linear or cosine ramp."""
        if not float(duration) > 0.0:
            raise ValueError(f"speed_change needs a duration > 0 (s), got {duration}")
        return cls(speed_times=jnp.array([start, start + duration], dtype=float),
                   speeds=jnp.array([speed_from, speed_to], dtype=float),
                   headings=jnp.full(1, float(heading)), shape=shape)

    def speed(self, t: Array) -> Array:
        """Tow-point speed U(t), m/s."""
        return interpolate(t, self.speed_times, self.speeds, self.shape)

    def heading(self, t: Array) -> Array:
        """Heading psi(t), rad."""
        return interpolate(t, self.heading_times, self.headings, self.shape)

    def velocity(self, t: Array) -> Array:
        """S(t): tow-point velocity, inertial (X, Y, Z-down) components, m/s."""
        u, psi = self.speed(t), self.heading(t)
        return jnp.stack([u * jnp.cos(psi), u * jnp.sin(psi), 0.0 * u])

    def check(self, prefix: str = "ship") -> None:
        """Knot times strictly increasing, as many values as knots, every number finite;
        start_position (3,) finite; shape "linear" or "cosine"."""
        for times, values in (("speed_times", "speeds"), ("heading_times", "headings")):
            t = check_array(f"{prefix}.{times}", getattr(self, times), shape=(None,),
                            increasing=True)
            v = check_array(f"{prefix}.{values}", getattr(self, values), shape=(None,))
            if t is not None and v is not None and t.shape != v.shape:
                raise ConfigError(f"{prefix}.{values}", as_plain(v),
                                  f"must have as many entries as {prefix}.{times} "
                                  f"({t.shape[0]}), got {v.shape[0]}")
        check_array(f"{prefix}.start_position", self.start_position, shape=(3,))
        if self.shape not in ("linear", "cosine"):
            raise ConfigError(f"{prefix}.interpolation", self.shape,
                              'must be "linear" or "cosine"')

    def with_heave(self, heave: "Heave") -> "HeavingShip":
        """This motion with the tow point heaving (see :class:`HeavingShip`)."""
        return HeavingShip(self, heave)


def _on_grid(t: Array, dt: Array, values: Array) -> Array:
    """Linear interpolation of ``values`` (M, ...) given at t_k = k dt; held outside."""
    m = values.shape[0]
    x = jnp.clip(t / dt, 0.0, m - 1.0)
    k = jnp.clip(jnp.floor(x), 0, m - 2).astype(int)
    frac = x - k
    return values[k] + frac * (values[k + 1] - values[k])


def _wrap(angle: Array) -> Array:
    """Angle in (-pi, pi]."""
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WaypointPath(AbstractShip):
    """A track through waypoints at constant speed (build it with :meth:`build`).

    The heading history psi_k on the grid t_k = k dt is precomputed; S(t) =
    speed (cos psi(t), sin psi(t), 0) with psi interpolated linearly in time (held
    after the grid's end: the ship then goes straight on).

    Attributes:
        dt: grid spacing, s.
        headings: (M,) heading at t_k, rad (continuous, not wrapped).
        speed: tow-point speed, m/s.
        start_position: (3,) tow point at t = 0, m (waypoint 0, Z of the tow point).
        waypoints: (K, 2) the waypoints (X, Y), m.
        track: (M, 2) the precomputed tow-point track (X, Y) at t_k, m (trapezoid
            rule on the grid; the simulator integrates its own).
        passed: (K,) time at which waypoint k was reached (within the acceptance
            radius; 0 for waypoint 0, inf if never), s.
    """

    dt: float = 1.0
    headings: Array = dataclasses.field(default_factory=lambda: jnp.zeros(2))
    speed: float = 3.14
    start_position: Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))
    waypoints: Array = dataclasses.field(default_factory=lambda: jnp.zeros((2, 2)))
    track: Array = dataclasses.field(default_factory=lambda: jnp.zeros((2, 2)))
    passed: Array = dataclasses.field(default_factory=lambda: jnp.zeros(2))

    @classmethod
    def build(cls, waypoints: Any, speed: Any, *, t_end: float, dt: float,
              turn_rate_max: Any, time_constant: Any, acceptance_radius: Any = None,
              depth: Any = 0.0) -> "WaypointPath":
        """Precompute the heading response along the waypoints with a ``lax.scan``.

        The ship starts at waypoints[0] heading for waypoints[1]. Each step of
        size dt moves the heading toward the line-of-sight bearing psi_los to the
        active waypoint with a first-order response of time constant T, limited to
        the turn rate r_max (exact discretisation of dpsi/dt = e / T):

            e = wrap(psi_los - psi),  psi <- psi + clip(e (1 - exp(-dt / T)),
                                                       -r_max dt, r_max dt),

        and the position by the trapezoid rule. The active waypoint advances when
        the ship comes within ``acceptance_radius`` of it; after the last, the
        heading is held.

        Args:
            waypoints: (K, 2) waypoints (X, Y), m, K >= 2.
            speed: tow-point speed, m/s (> 0).
            t_end: end of the grid, s (Python float; sets the grid size); dt: its
                spacing, s.
            turn_rate_max: r_max, rad/s (> 0).
            time_constant: T, s (> 0).
            acceptance_radius: m; default 2 speed max(2 T / pi, 1 / r_max), twice
                the radius of the circle on which the pursuit could orbit a
                waypoint (heading error 90 deg), so the ship cannot circle one.
            depth: Z of the tow point, m (start_position[2]).

        Traceable in every argument but ``t_end`` and ``dt`` (and differentiable
        almost everywhere: the waypoint switches are discrete).
        """
        wp = jnp.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] != 2:
            raise ValueError(f"waypoints must have shape (K, 2) with K >= 2, got {wp.shape}")
        t_end, dt = float(t_end), float(dt)
        n = int(round(t_end / dt)) + 1
        speed = jnp.asarray(speed, dtype=float)
        r_max = jnp.asarray(turn_rate_max, dtype=float)
        tc = jnp.asarray(time_constant, dtype=float)
        if acceptance_radius is None:
            acceptance_radius = 2.0 * speed * jnp.maximum(2.0 * tc / jnp.pi, 1.0 / r_max)
        radius = jnp.asarray(acceptance_radius, dtype=float)
        n_wp = wp.shape[0]
        d01 = wp[1] - wp[0]
        psi0 = jnp.arctan2(d01[1], d01[0])
        blend = -jnp.expm1(-dt / tc)

        def step(carry, k):
            pos, psi, active, passed = carry
            target = wp[jnp.minimum(active, n_wp - 1)]
            rel = target - pos
            los = jnp.arctan2(rel[1], rel[0])
            err = jnp.where(active < n_wp, _wrap(los - psi), 0.0)
            new_psi = psi + jnp.clip(err * blend, -r_max * dt, r_max * dt)
            v0 = jnp.stack([jnp.cos(psi), jnp.sin(psi)])
            v1 = jnp.stack([jnp.cos(new_psi), jnp.sin(new_psi)])
            new_pos = pos + 0.5 * dt * speed * (v0 + v1)
            t_new = (k + 1) * dt
            reached = (active < n_wp) & (jnp.sum((target - new_pos) ** 2) <= radius**2)
            passed = jnp.where(reached & (jnp.arange(n_wp) == active), t_new, passed)
            active = active + reached.astype(active.dtype)
            return (new_pos, new_psi, active, passed), (new_pos, new_psi)

        passed0 = jnp.full(n_wp, jnp.inf).at[0].set(0.0)
        carry0 = (wp[0], psi0, jnp.asarray(1), passed0)
        (_, _, _, passed), (track, psi) = lax.scan(step, carry0, jnp.arange(n - 1))
        headings = jnp.concatenate([psi0[None], psi])
        track = jnp.concatenate([wp[0][None], track])
        start = jnp.concatenate([wp[0], jnp.asarray(depth, dtype=float)[None]])
        return cls(dt=jnp.asarray(dt), headings=headings, speed=speed, start_position=start,
                   waypoints=wp, track=track, passed=passed)

    @property
    def times(self) -> Array:
        """(M,) grid times, s."""
        return jnp.arange(jnp.shape(self.headings)[-1]) * self.dt

    def heading(self, t: Array) -> Array:
        """Heading psi(t), rad."""
        return _on_grid(t, self.dt, jnp.asarray(self.headings, dtype=float))

    def velocity(self, t: Array) -> Array:
        """S(t): tow-point velocity, inertial (X, Y, Z-down) components, m/s."""
        psi = self.heading(t)
        u = jnp.asarray(self.speed, dtype=float)
        return jnp.stack([u * jnp.cos(psi), u * jnp.sin(psi), 0.0 * psi])

    def check(self, prefix: str = "ship") -> None:
        """Waypoints (K, 2) finite with K >= 2, no two consecutive ones equal; speed > 0
        (m/s); dt > 0 (s); headings, track and start_position finite."""
        wp = check_array(f"{prefix}.waypoints", self.waypoints, shape=(None, 2))
        if wp is not None:
            if wp.shape[0] < 2:
                raise ConfigError(f"{prefix}.waypoints", as_plain(wp),
                                  "needs at least two waypoints [x, y] (m)")
            same = np.flatnonzero(np.all(np.diff(wp, axis=0) == 0.0, axis=1))
            if same.size:
                i = int(same[0])
                raise ConfigError(f"{prefix}.waypoints", as_plain(wp),
                                  f"waypoints [{i}] and [{i + 1}] are the same point")
        check_number(f"{prefix}.speed", self.speed, minimum=0.0, strict=True)
        check_number(f"{prefix}.dt", self.dt, minimum=0.0, strict=True)
        check_array(f"{prefix}.headings", self.headings, shape=(None,))
        check_array(f"{prefix}.track", self.track, shape=(None, 2))
        check_array(f"{prefix}.start_position", self.start_position, shape=(3,))

    def with_heave(self, heave: "Heave") -> "HeavingShip":
        """This path with the tow point heaving (see :class:`HeavingShip`)."""
        return HeavingShip(self, heave)


def pierson_moskowitz_spectrum(omega: Array, hs: Any, tp: Any) -> Array:
    """Pierson-Moskowitz wave spectrum S(omega), m^2 s (DNV-RP-C205 Eq. 3.5.5).

    S(omega) = 5/16 Hs^2 omega_p^4 omega^-5 exp(-5/4 (omega / omega_p)^-4), with
    omega_p = 2 pi / Tp; its integral over 0 < omega < inf is Hs^2 / 16.
    """
    omega = jnp.asarray(omega, dtype=float)
    wp = 2.0 * jnp.pi / jnp.asarray(tp, dtype=float)
    safe = jnp.where(omega > 0.0, omega, 1.0)
    s = 5.0 / 16.0 * hs**2 * wp**4 * safe**-5 * jnp.exp(-1.25 * (safe / wp) ** -4)
    return jnp.where(omega > 0.0, s, 0.0)


def jonswap_spectrum(omega: Array, hs: Any, tp: Any, gamma: Any = 3.3) -> Array:
    """JONSWAP spectrum S(omega), m^2 s (DNV-RP-C205 Eq. 3.5.6).

    S_J = A_gamma S_PM gamma^exp(-(omega - omega_p)^2 / (2 sigma^2 omega_p^2)),
    sigma = 0.07 (omega <= omega_p) or 0.09, A_gamma = 1 - 0.287 ln gamma (so the
    integral is approximately Hs^2 / 16); gamma = 1 is Pierson-Moskowitz.
    """
    omega = jnp.asarray(omega, dtype=float)
    wp = 2.0 * jnp.pi / jnp.asarray(tp, dtype=float)
    sigma = jnp.where(omega <= wp, 0.07, 0.09)
    peak = jnp.exp(-0.5 * ((omega - wp) / (sigma * wp)) ** 2)
    return (1.0 - 0.287 * jnp.log(gamma)) * pierson_moskowitz_spectrum(omega, hs, tp) \
        * gamma**peak


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Heave:
    """Vertical motion of the tow point: a sum of sinusoids, faded in from ``start``.

    zeta(t) = r(tau) sum_i a_i sin(2 pi tau / T_i + phi_i), tau = t - start (m, +Z
    down), with the ramp r(tau) = 0 for tau < 0, 3x^2 - 2x^3 (x = tau / ramp) up to
    tau = ramp, then 1 (ramp = 0: a step at tau = 0). The tow point's vertical
    velocity is w(t) = dzeta/dt (exact derivative). Note that zeta(start) and
    w(start) need not be 0 without a ramp: the simulator's tow point then starts
    heaving with a jump in velocity, and the steady state (at t = 0 with S(0)) is
    only a steady tow if w(0) = 0 (start > 0, or a ramp).

    Attributes:
        amplitudes: (n,) a_i, m.
        periods: (n,) T_i, s (> 0).
        phases: (n,) phi_i, rad.
        start: when the heave begins, s.
        ramp: fade-in duration, s (>= 0).
    """

    amplitudes: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    periods: Array = dataclasses.field(default_factory=lambda: jnp.full(1, 8.0))
    phases: Array = dataclasses.field(default_factory=lambda: jnp.zeros(1))
    start: float = 0.0
    ramp: float = 0.0

    @classmethod
    def from_spectrum(cls, key: Array, *, hs: Any, tp: Any, spectrum: str = "jonswap",
                      gamma: Any = 3.3, n_components: int = 32,
                      omega_range: tuple[float, float] = (0.5, 4.0), start: Any = 0.0,
                      ramp: Any = 0.0) -> "Heave":
        """A random-phase sample of a wave spectrum, with a heave RAO of 1.

        The tow point follows the wave elevation (response amplitude operator 1 at
        every frequency: a small ship, or a tow point at the centre of flotation
        of a ship that contours the waves). n frequencies omega_i at the midpoints
        of n equal bins over omega_range (in units of omega_p = 2 pi / Tp),
        amplitudes a_i = sqrt(2 S(omega_i) d_omega) and phases uniform in
        [0, 2 pi) drawn from ``key`` (deterministic for a key; ``vmap``-able). The
        sample repeats after 2 pi / d_omega.

        Args:
            key: ``jax.random`` key.
            hs: significant wave height Hs, m; tp: peak period Tp, s.
            spectrum: "jonswap" or "pierson_moskowitz" (static).
            gamma: JONSWAP peak enhancement factor (1 to 7).
            n_components: number of sinusoids (static).
            omega_range: (low, high) frequencies as multiples of omega_p.
            start, ramp: see the class.
        """
        if spectrum not in ("jonswap", "pierson_moskowitz"):
            raise ValueError(f'spectrum must be "jonswap" or "pierson_moskowitz", got '
                             f"{spectrum!r}")
        wp = 2.0 * jnp.pi / jnp.asarray(tp, dtype=float)
        lo, hi = float(omega_range[0]), float(omega_range[1])
        d_omega = (hi - lo) * wp / n_components
        omega = (lo + (jnp.arange(n_components) + 0.5) * (hi - lo) / n_components) * wp
        if spectrum == "jonswap":
            s = jonswap_spectrum(omega, hs, tp, gamma)
        else:
            s = pierson_moskowitz_spectrum(omega, hs, tp)
        phases = jax.random.uniform(key, (n_components,), dtype=float, maxval=2.0 * jnp.pi)
        return cls(amplitudes=jnp.sqrt(2.0 * s * d_omega), periods=2.0 * jnp.pi / omega,
                   phases=phases, start=jnp.asarray(start, dtype=float),
                   ramp=jnp.asarray(ramp, dtype=float))

    def _ramp(self, tau: Array) -> tuple[Array, Array]:
        """(r(tau), dr/dtau)."""
        ramp = jnp.asarray(self.ramp, dtype=float)
        has_ramp = ramp > 0.0
        safe = jnp.where(has_ramp, ramp, 1.0)
        x = jnp.clip(tau / safe, 0.0, 1.0)
        inside = has_ramp & (tau > 0.0) & (tau < ramp)
        r = jnp.where(has_ramp, x * x * (3.0 - 2.0 * x), jnp.where(tau >= 0.0, 1.0, 0.0))
        dr = jnp.where(inside, 6.0 * x * (1.0 - x) / safe, 0.0)
        return r, dr

    def _series(self, tau: Array) -> tuple[Array, Array]:
        """(sum a sin(w tau + phi), sum a w cos(w tau + phi))."""
        a = jnp.asarray(self.amplitudes, dtype=float)
        w = 2.0 * jnp.pi / jnp.asarray(self.periods, dtype=float)
        arg = w * tau + jnp.asarray(self.phases, dtype=float)
        return jnp.sum(a * jnp.sin(arg)), jnp.sum(a * w * jnp.cos(arg))

    def check(self, prefix: str = "ship") -> None:
        """Amplitudes (n,) finite (m), periods (n,) > 0 (s), phases (n,) finite (rad),
        start finite (s), ramp >= 0 (s); named ``ship.heave_amplitude``,
        ``ship.heave_period_s``, ``ship.heave_phase_deg``, ``ship.heave_start_s``,
        ``ship.heave_ramp_s``."""
        a = check_array(f"{prefix}.heave_amplitude", atleast_1d(self.amplitudes),
                        shape=(None,))
        p = check_array(f"{prefix}.heave_period_s", atleast_1d(self.periods), shape=(None,))
        f = check_array(f"{prefix}.heave_phase_deg", atleast_1d(self.phases), shape=(None,))
        if p is not None and np.any(p <= 0.0):
            raise ConfigError(f"{prefix}.heave_period_s", as_plain(p),
                              "every period must be > 0 (s)")
        for name, arr in (("heave_period_s", p), ("heave_phase_deg", f)):
            if a is not None and arr is not None and arr.shape != a.shape:
                raise ConfigError(f"{prefix}.{name}", as_plain(arr),
                                  f"must have as many entries as {prefix}.heave_amplitude "
                                  f"({a.shape[0]}), got {arr.shape[0]}")
        check_number(f"{prefix}.heave_start_s", self.start)
        check_number(f"{prefix}.heave_ramp_s", self.ramp, minimum=0.0)

    def displacement(self, t: Array) -> Array:
        """zeta(t), m (+ down)."""
        tau = t - self.start
        r, _ = self._ramp(tau)
        z, _ = self._series(tau)
        return r * z

    def velocity(self, t: Array) -> Array:
        """w(t) = dzeta/dt, m/s (+ down)."""
        tau = t - self.start
        r, dr = self._ramp(tau)
        z, dz = self._series(tau)
        return jnp.where(tau >= 0.0, dr * z + r * dz, 0.0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HeavingShip(AbstractShip):
    """Any ship model with its tow point heaving: S(t) = S_ship(t) + (0, 0, w(t)).

    Attributes:
        ship: the horizontal motion (:class:`ShipMotion`, :class:`WaypointPath`, ...).
        heave: the :class:`Heave`.
    """

    ship: Any = dataclasses.field(default_factory=ShipMotion)
    heave: Heave = dataclasses.field(default_factory=Heave)

    def check(self, prefix: str = "ship") -> None:
        """Its ship's checks and its heave's (named ``ship.heave_*``)."""
        if not isinstance(self.ship, AbstractShip):
            raise ConfigError(f"{prefix}.type", type(self.ship).__name__,
                              "a heaving ship's ship must be a ship model (an AbstractShip)")
        self.ship.check(prefix)
        self.heave.check(prefix)

    @property
    def start_position(self) -> Array:
        """(3,) tow point at t = 0, m (the ship's)."""
        return self.ship.start_position

    @property
    def shape(self) -> str:
        """The ship's schedule interpolation ("linear" if it has none)."""
        return getattr(self.ship, "shape", "linear")

    def heading(self, t: Array) -> Array:
        """The ship's heading, rad."""
        return self.ship.heading(t)

    def velocity(self, t: Array) -> Array:
        """S(t): tow-point velocity, inertial (X, Y, Z-down) components, m/s."""
        return self.ship.velocity(t) + jnp.stack([0.0, 0.0, 1.0]) * self.heave.velocity(t)


def with_heave(ship: Any, heave: Heave | None) -> Any:
    """``ship`` with a heaving tow point (``ship`` itself when ``heave`` is None)."""
    return ship if heave is None else HeavingShip(ship, heave)

"""Scalar measures of a :class:`~towjax.trajectory.Trajectory`: the one place where
reports and objectives get their numbers.

Side by side:

- *metrics* (:func:`metrics`, traceable and vmappable): the numbers a report quotes,
  hard max/abs and all; :func:`report` is the same dict as Python numbers for one
  concrete run, with the correlation of the first control with the command and the
  timings (``towjax paper``'s ``summary.json``, ``Scenario.evaluate``, the tuning
  summaries; the Monte Carlo statistics are :func:`metrics` of every member);
- *smooth twins* (:func:`depth_rms`, :func:`smooth_max_abs`, the penalties): the
  differentiable versions objectives use (:mod:`tuning.objectives`).

Deflections are measured as applied, step by step (``step_deflections``): the
fraction of time at a limit counts steps.

All take a time window ``t_from <= t <= t_to`` (s): the paper evaluates from 400 s,
100 s after the controller is switched on.
"""

import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.trajectory import Trajectory


def window(traj: Trajectory, t_from: float = 400.0, t_to: float | None = None) -> Array:
    """(n+1,) weights 1 inside the window, 0 outside (output samples)."""
    m = traj.t >= t_from - 1e-9
    if t_to is not None:
        m = m & (traj.t <= t_to + 1e-9)
    return m.astype(traj.t.dtype)


def _step_window(traj: Trajectory, t_from: float, t_to: float | None) -> Array:
    n = traj.step_deflections.shape[0]
    t = traj.t[0] + traj.dt * jnp.arange(1, n + 1)
    m = t >= t_from - 1e-9
    if t_to is not None:
        m = m & (t <= t_to + 1e-9)
    return m.astype(t.dtype)


def _wmean(x: Array, w: Array) -> Array:
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def depth_error(traj: Trajectory) -> Array:
    """(n+1,) depth minus commanded depth, m."""
    return traj.depth - traj.depth_command


def pitch_error(traj: Trajectory) -> Array:
    """(n+1,) pitch minus commanded pitch, rad."""
    return traj.pitch - traj.pitch_command


def rms(x: Array, w: Array, floor: float = 1e-12) -> Array:
    """Weighted RMS; ``floor`` keeps the derivative finite at zero."""
    return jnp.sqrt(_wmean(x**2, w) + floor)


def depth_rms(traj: Trajectory, t_from: float = 400.0, t_to: float | None = None) -> Array:
    """RMS depth-tracking error over the window, m."""
    return rms(depth_error(traj), window(traj, t_from, t_to))


def pitch_rms(traj: Trajectory, t_from: float = 400.0, t_to: float | None = None) -> Array:
    """RMS pitch-tracking error over the window, rad."""
    return rms(pitch_error(traj), window(traj, t_from, t_to))


def smooth_max_abs(x: Array, w: Array, sharpness: float = 50.0) -> Array:
    """A smooth upper bound of max |x| over the window: (1/s) log sum w exp(s |x|), with
    |x| smoothed as sqrt(x^2 + eps). Exceeds the max by at most log(n)/s (units of x
    times ``sharpness`` must be O(1e2) for a tight bound: scale x first)."""
    a = jnp.sqrt(x**2 + 1e-12)
    big = jnp.max(jnp.where(w > 0, a, -jnp.inf))
    # samples outside the window are masked in the exponent: a large one there would
    # overflow exp to inf, and 0 * inf is NaN
    z = jnp.where(w > 0, sharpness * (a - big), -jnp.inf)
    return big + jnp.log(jnp.sum(w * jnp.exp(z))) / sharpness


def control_effort(traj: Trajectory, t_from: float = 400.0, t_to: float | None = None) -> Array:
    """Mean squared deflection away from the trim (the run's initial deflections), rad^2."""
    w = _step_window(traj, t_from, t_to)
    dev = traj.step_deflections - traj.deflections[0]
    return _wmean(jnp.sum(dev**2, axis=1), w)


def control_rate(traj: Trajectory, t_from: float = 400.0, t_to: float | None = None) -> Array:
    """Mean squared deflection rate, (rad/s)^2."""
    u = jnp.concatenate([traj.deflections[:1], traj.step_deflections], axis=0)
    rate = jnp.diff(u, axis=0) / traj.dt
    return _wmean(jnp.sum(rate**2, axis=1), _step_window(traj, t_from, t_to))


def limit_penalty(traj: Trajectory, limit: float, margin: float = 0.0, t_from: float = 0.0,
                  t_to: float | None = None) -> Array:
    """Mean squared excess of |deflection| over ``limit - margin`` (rad^2): zero while the
    surfaces stay clear of their limit by ``margin`` (rad)."""
    w = _step_window(traj, t_from, t_to)
    excess = jnp.maximum(jnp.abs(traj.step_deflections) - (limit - margin), 0.0)
    return _wmean(jnp.sum(excess**2, axis=1), w)


def rate_penalty(traj: Trajectory, rate_limit: float, margin: float = 0.0,
                 t_from: float = 0.0, t_to: float | None = None) -> Array:
    """Mean squared excess of |deflection rate| over ``rate_limit - margin``, (rad/s)^2."""
    u = jnp.concatenate([traj.deflections[:1], traj.step_deflections], axis=0)
    rate = jnp.abs(jnp.diff(u, axis=0)) / traj.dt
    excess = jnp.maximum(rate - (rate_limit - margin), 0.0)
    return _wmean(jnp.sum(excess**2, axis=1), _step_window(traj, t_from, t_to))


def tension_penalty(traj: Trajectory, max_tension: float, t_from: float = 0.0,
                    t_to: float | None = None) -> Array:
    """Mean squared relative excess of the top tension over ``max_tension`` (N)."""
    excess = jnp.maximum(traj.top_tension / max_tension - 1.0, 0.0)
    return _wmean(excess**2, window(traj, t_from, t_to))


def metrics(traj: Trajectory, t_from: float = 400.0, limit: float | None = None,
            seabed_depth: float | None = None) -> dict:
    """Report metrics over the window (the keys of ``towjax paper``'s summary, where
    they apply). ``limit``: deflection limit, rad (for the fraction of time at it);
    ``seabed_depth``: m (for the minimum clearance under the body)."""
    w = window(traj, t_from)
    on = w > 0
    err = depth_error(traj)
    out = {
        "depth_rms_error_m": jnp.sqrt(_wmean(err**2, w)),
        "depth_max_error_m": jnp.max(jnp.where(on, jnp.abs(err), 0.0)),
        "pitch_max_abs_deg": jnp.degrees(jnp.max(jnp.where(on, jnp.abs(traj.pitch), 0.0))),
        "pitch_rms_error_deg": jnp.degrees(jnp.sqrt(_wmean(pitch_error(traj)**2, w))),
        "top_tension_max_N": jnp.max(traj.top_tension),
        "newton_max_iterations": jnp.max(traj.newton_iterations),
        # logical_not: a concrete run's steady_ok is a Python bool, and ~True is -2
        "failed": (jnp.asarray(traj.status) != 0) | jnp.logical_not(traj.steady_ok),
    }
    if limit is not None:
        sw = _step_window(traj, t_from, None)
        at = jnp.any(jnp.abs(traj.step_deflections) >= limit - 1e-6, axis=1)
        out["time_at_deflection_limit_frac"] = _wmean(at.astype(sw.dtype), sw)
    if seabed_depth is not None:
        out["min_seabed_clearance_m"] = jnp.min(seabed_depth - traj.depth)
    return out


def command_correlation(traj: Trajectory, t_from: float = 400.0, index: int = 0) -> Array:
    """Correlation coefficient of control ``index``'s deflection with the commanded depth
    over the window (output times; the paper: the main wing's is negative, a deeper
    command means less lift)."""
    w = window(traj, t_from)
    u, c = traj.deflections[:, index], traj.depth_command
    du, dc = u - _wmean(u, w), c - _wmean(c, w)
    return _wmean(du * dc, w) / jnp.sqrt(_wmean(du**2, w) * _wmean(dc**2, w))


def report(traj: Trajectory, t_from: float = 400.0, limit: float | None = None,
           seabed_depth: float | None = None, control_names: tuple[str, ...] = ()) -> dict:
    """:func:`metrics` of one concrete run as Python numbers (JSON-ready), with
    ``{name}_corr_with_cmd`` (:func:`command_correlation` of the first control, named
    by ``control_names[0]``, e.g. ``delta_main``) and the run's ``compile_s``, ``run_s``.

    Raises ValueError when no output time lies in the window (``t >= t_from``, s)."""
    t = np.asarray(traj.t)
    if not np.any(t >= t_from - 1e-9):
        raise ValueError(f"no output time at or after {t_from:g} s (run ends at "
                         f"{float(t[-1]):g} s)")
    out = {k: np.asarray(v).item() for k, v in
           metrics(traj, t_from=t_from, limit=limit, seabed_depth=seabed_depth).items()}
    if control_names and np.shape(traj.deflections)[-1] > 0:
        corr = command_correlation(traj, t_from)
        out[f"{control_names[0]}_corr_with_cmd"] = float(corr)
    out["compile_s"], out["run_s"] = float(traj.compile_s), float(traj.run_s)
    return out

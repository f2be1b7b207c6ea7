"""Checks of single values, shared by every part of towjax that takes input: numbers,
integers, arrays, symmetric matrices, the run's time grid, and the sampling arguments
of a Gauss-Markov current. Each raises :class:`~towjax.errors.ConfigError` naming the
field; values that are JAX tracers are skipped (nothing to check inside ``jit``).

This module depends on nothing else in towjax but the errors, so that the physics
modules can check their own arguments (:mod:`towjax.validation` checks whole systems).
"""

import math
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from towjax.errors import ConfigError

#: Relative tolerance of the symmetry check of mass and inertia matrices.
SYMMETRY_RTOL = 1e-9


#: Runs longer than this many steps are refused before compiling (a typo in dt is the
#: usual cause); ``TOWJAX_MAX_STEPS`` raises the bound.
MAX_STEPS = 50_000_000
#: The most memory the stored outputs of a run may take, bytes (``TOWJAX_MAX_OUTPUT_GB``).
MAX_OUTPUT_BYTES = 8 * 2**30


def _env_bound(name: str, default: float) -> float:
    import os

    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(name, raw, "must be a number > 0")
    return value


def time_grid(dt: Any, t_end: Any, output_interval: Any = None, *, prefix: str = "",
              n_nodes: int | None = None) -> tuple[int, int]:
    """The run's time grid: ``(n_out, every)``, outputs and steps per output.

    dt, t_end and output_interval (None: every step) are finite numbers > 0 (s),
    output_interval a whole multiple of dt and t_end of output_interval; the number of
    steps is at most :data:`MAX_STEPS` and, with ``n_nodes``, the stored outputs
    (nodes x 9 values) at most :data:`MAX_OUTPUT_BYTES`. Errors name
    ``prefix + "dt"`` etc. (``"simulation."`` for a configuration file).
    """
    values = {}
    for name, v in (("dt", dt), ("t_end", t_end), ("output_interval", output_interval)):
        if v is None and name == "output_interval":
            values[name] = None
            continue
        if is_traced(v):
            raise ConfigError(f"{prefix}{name}", "a traced value", "must be a concrete number "
                              "(it sets the number of steps, fixed when compiling)")
        if not isinstance(v, bool) and not isinstance(v, numbers.Real) and np.ndim(v) == 0:
            try:  # a NumPy or JAX scalar
                v = float(v)
            except (TypeError, ValueError):
                pass
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) \
                or not v > 0.0:
            raise ConfigError(f"{prefix}{name}", v, "must be a finite number > 0 (s)")
        values[name] = float(v)
    dt, t_end, output_interval = values["dt"], values["t_end"], values["output_interval"]
    interval = dt if output_interval is None else output_interval
    every = round(interval / dt)
    if every < 1 or abs(every * dt - interval) > 1e-9 * interval:
        raise ConfigError(f"{prefix}output_interval", output_interval,
                          f"must be a whole multiple of {prefix}dt = {dt:g} s")
    n_out = round(t_end / interval)
    if n_out < 1 or abs(n_out * interval - t_end) > 1e-9 * t_end:
        raise ConfigError(f"{prefix}t_end", t_end,
                          f"must be a whole multiple of the output interval {interval:g} s")
    n_steps = n_out * every
    max_steps = _env_bound("TOWJAX_MAX_STEPS", MAX_STEPS)
    if n_steps > max_steps:
        raise ConfigError(f"{prefix}dt", dt, f"gives {n_steps:,} steps to t_end = {t_end:g} s, "
                          f"more than {int(max_steps):,} (set TOWJAX_MAX_STEPS to allow more)")
    if n_nodes is not None:
        size = (n_out + 1) * n_nodes * 9 * 8
        max_bytes = _env_bound("TOWJAX_MAX_OUTPUT_GB", MAX_OUTPUT_BYTES / 2**30) * 2**30
        if size > max_bytes:
            raise ConfigError(f"{prefix}output_interval", interval,
                              f"stores {n_out + 1:,} outputs of {n_nodes} nodes "
                              f"({size / 2**30:.1f} GB), more than {max_bytes / 2**30:g} GB "
                              "(a longer output interval, or set TOWJAX_MAX_OUTPUT_GB)")
    return int(n_out), int(every)


def is_traced(value: Any) -> bool:
    """True if ``value`` is (or contains) a JAX tracer, i.e. has no concrete value."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(value))


def as_array(value: Any, dtype: Any = float) -> jax.Array:
    """``value`` as a JAX array of ``dtype``: a concrete value by a transfer (``jnp.asarray``
    of a list or a Python float compiles a small program, tens of ms each, a few dozen in a
    command), a traced one by ``jnp.asarray``."""
    if is_traced(value):
        return jnp.asarray(value, dtype=dtype)
    return jax.device_put(np.asarray(value, dtype=dtype))


def must_trace(value: Any) -> bool:
    """True if a computation on ``value`` can only be traced: ``value`` holds a tracer,
    or ``jax.jit`` is tracing (then every array computed even from constants closed
    over is abstract, so no Python-side check or conversion of a result can run).
    The entry points with a concrete path (checks, compiled segments, raised errors)
    and a traced one choose by this."""
    # (a transfer, not jnp.zeros: no program compiled for the probe)
    return is_traced(value) or isinstance(jax.device_put(np.float64(0.0)), jax.core.Tracer)


def as_scalar(field: str, value: Any) -> float:
    """``value`` as a Python float, or ConfigError if it is not a real scalar number."""
    if isinstance(value, bool | np.bool_) or isinstance(value, str):
        raise ConfigError(field, value, "must be a number")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001 (anything unconvertible is a bad value)
        raise ConfigError(field, value, "must be a number") from exc
    if arr.shape != () or arr.dtype.kind not in "iuf":
        raise ConfigError(field, value, "must be a real scalar number")
    return float(arr)


def check_number(field: str, value: Any, *, minimum: float | None = None,
                 strict: bool = False) -> None:
    """Check that ``value`` is a finite real number, optionally >= (or >) ``minimum``.

    Args:
        field: dotted name for the error message (e.g. ``"cable.length"``).
        value: the value; a JAX tracer is accepted unchecked.
        minimum: lower bound, or None for none.
        strict: require ``value > minimum`` instead of ``value >= minimum``.

    Raises:
        ConfigError: naming ``field``, the value and what is allowed.
    """
    if is_traced(value):
        return
    v = as_scalar(field, value)
    if not math.isfinite(v):
        raise ConfigError(field, value, "must be a finite number")
    if minimum is not None:
        if strict and not v > minimum:
            raise ConfigError(field, value, f"must be a finite number > {minimum:g}")
        if not strict and not v >= minimum:
            raise ConfigError(field, value, f"must be a finite number >= {minimum:g}")


def check_integer(field: str, value: Any, *, minimum: int | None = None) -> None:
    """Check that ``value`` is an integer (not a bool, not a float), optionally >= ``minimum``."""
    if is_traced(value):
        return
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ConfigError(field, value, "must be an integer")
    if minimum is not None and int(value) < minimum:
        raise ConfigError(field, value, f"must be an integer >= {minimum}")


def check_array(field: str, value: Any, *, shape: tuple[int | None, ...] | None = None,
                minimum: float | None = None, increasing: bool = False) -> np.ndarray | None:
    """Check a real array: its shape (None entries are free, and must be >= 1), finiteness,
    an optional lower bound and strictly increasing entries. Returns it as NumPy
    (None if traced)."""
    if is_traced(value):
        return None
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001
        raise ConfigError(field, value, "must be an array of numbers") from exc
    if arr.dtype.kind not in "iuf":
        raise ConfigError(field, value, "must be an array of real numbers")
    arr = arr.astype(float)
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            (n is None and m >= 1) or n == m for n, m in zip(shape, arr.shape, strict=False))
        if not ok:
            want = "(" + ", ".join("K" if n is None else str(n) for n in shape) + \
                ("," if len(shape) == 1 else "") + ")"
            raise ConfigError(field, as_plain(arr), f"must have shape {want}, got {arr.shape}"
                              + (" with K >= 1" if None in shape else ""))
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, as_plain(arr), "every entry must be a finite number")
    if minimum is not None and np.any(arr < minimum):
        raise ConfigError(field, as_plain(arr), f"every entry must be >= {minimum:g}")
    if increasing and arr.ndim == 1 and np.any(np.diff(arr) <= 0.0):
        raise ConfigError(field, as_plain(arr), "entries must be strictly increasing")
    return arr


def check_symmetric(field: str, value: Any, *, positive_definite: bool = False) -> None:
    """Check that a square matrix is finite and symmetric (to ``SYMMETRY_RTOL`` of its
    largest entry), optionally positive definite. A traced value is accepted unchecked."""
    if is_traced(value):
        return
    m = check_array(field, value)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ConfigError(field, as_plain(m), f"must be a square matrix, got shape {m.shape}")
    scale = float(np.max(np.abs(m))) if m.size else 0.0
    asym = float(np.max(np.abs(m - m.T))) if m.size else 0.0
    if asym > SYMMETRY_RTOL * scale:
        i, j = np.unravel_index(int(np.argmax(np.abs(m - m.T))), m.shape)
        raise ConfigError(field, as_plain(m), f"must be symmetric: entry [{i}][{j}] = "
                          f"{m[i, j]:g} but [{j}][{i}] = {m[j, i]:g}")
    if positive_definite:
        eig = np.linalg.eigvalsh(0.5 * (m + m.T))
        if not eig[0] > 0.0:
            raise ConfigError(field, as_plain(m), "must be positive definite (smallest "
                              f"eigenvalue {eig[0]:.4g})")


def atleast_1d(value: Any) -> Any:
    """``value`` as a NumPy array with at least one dimension (tracers untouched)."""
    return value if is_traced(value) else np.atleast_1d(np.asarray(value))


def check_finite_leaves(tree: Any, prefix: str) -> None:
    """Every numeric leaf of the PyTree ``tree`` finite (tracers and strings skipped);
    a ConfigError names the leaf by its path (``prefix.field[i]``)."""
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        if is_traced(leaf) or isinstance(leaf, str):
            continue
        arr = np.asarray(leaf)
        if arr.dtype.kind in "iuf" and not np.all(np.isfinite(arr)):
            name = prefix + "".join(
                f".{k.name}" if hasattr(k, "name") else f"[{getattr(k, 'idx', k)}]"
                for k in path)
            raise ConfigError(name, as_plain(arr), "every entry must be a finite number")


def as_plain(arr: np.ndarray) -> Any:
    """Array as nested Python lists (readable in error messages)."""
    return np.asarray(arr).tolist()


def validate_gauss_markov(*, t_end: Any, dt: Any, mean_speed: Any, speed_sigma: Any,
                          speed_tau: Any, mean_direction: Any, direction_sigma: Any,
                          direction_tau: Any, speed_limits: Any = None,
                          prefix: str = "current") -> None:
    """Arguments of :meth:`~towjax.currents.GaussMarkovCurrent.sample` (named
    ``<prefix>.<argument>``): t_end >= 0 and dt > 0 (s); means finite; sigmas >= 0;
    correlation times tau > 0 (s); speed_limits [lower, upper] with lower < upper.
    Traced values are skipped."""
    check_number(f"{prefix}.t_end", t_end, minimum=0.0)
    check_number(f"{prefix}.dt", dt, minimum=0.0, strict=True)
    for name, mean, sigma, tau in (("speed", mean_speed, speed_sigma, speed_tau),
                                   ("direction", mean_direction, direction_sigma,
                                    direction_tau)):
        check_number(f"{prefix}.mean_{name}", mean)
        check_number(f"{prefix}.{name}_sigma", sigma, minimum=0.0)
        check_number(f"{prefix}.{name}_tau", tau, minimum=0.0, strict=True)
    if speed_limits is not None and not is_traced(speed_limits):
        lim = np.asarray(speed_limits, dtype=float)
        if lim.shape != (2,) or np.isnan(lim).any() or not lim[0] < lim[1]:
            raise ConfigError(f"{prefix}.speed_limits", as_plain(lim),
                              "must be [lower, upper] (m/s) with lower < upper")

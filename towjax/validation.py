"""Checks of the concrete values of a :class:`~towjax.system.TowSystem`.

:func:`validate_system` raises :class:`~towjax.errors.ConfigError` naming the
offending field with the dotted names of the TOML configuration
(``cable.length``, ``water.density``, ``body.mass``, ...; see :mod:`towjax.config`).
The ship's schedules are named after :class:`~towjax.ship.ShipMotion`'s attributes
(``ship.speed_times``, ``ship.speeds``, ``ship.heading_times``, ``ship.headings``,
``ship.start_position``); :mod:`towjax.config` checks the TOML-level ship keys
itself before it builds the schedules, so a configuration error always names a
TOML key.

Every number must be finite. Values that are JAX tracers are skipped, so calling
these functions inside ``jax.jit`` / ``jax.grad`` is harmless (they check nothing
there; call them on concrete inputs at the Python entry point).
"""

import math
import numbers
from typing import Any

import jax
import numpy as np

from towjax.cable import Cable
from towjax.currents import UniformCurrent
from towjax.errors import ConfigError
from towjax.ship import ShipMotion
from towjax.system import TowSystem
from towjax.terminals import Anchor, PointBody
from towjax.water import Water

__all__ = [
    "check_array",
    "check_integer",
    "check_number",
    "is_traced",
    "validate_cable",
    "validate_current",
    "validate_ship",
    "validate_system",
    "validate_terminal",
    "validate_water",
]


def is_traced(value: Any) -> bool:
    """True if ``value`` is (or contains) a JAX tracer, i.e. has no concrete value."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(value))


def _scalar(field: str, value: Any) -> float:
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
    v = _scalar(field, value)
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
            raise ConfigError(field, _plain(arr), f"must have shape {want}, got {arr.shape}"
                              + (" with K >= 1" if None in shape else ""))
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, _plain(arr), "every entry must be a finite number")
    if minimum is not None and np.any(arr < minimum):
        raise ConfigError(field, _plain(arr), f"every entry must be >= {minimum:g}")
    if increasing and arr.ndim == 1 and np.any(np.diff(arr) <= 0.0):
        raise ConfigError(field, _plain(arr), "entries must be strictly increasing")
    return arr


def _plain(arr: np.ndarray) -> Any:
    """Array as nested Python lists (readable in error messages)."""
    return np.asarray(arr).tolist()


def validate_cable(cable: Cable, prefix: str = "cable") -> None:
    """Cable: length, diameter, mass_per_length, EA, grid_ratio > 0; Cdn, Cdt, Ca >= 0;
    n_segments an integer >= 2."""
    check_integer(f"{prefix}.n_segments", cable.n_segments, minimum=2)
    for name in ("length", "diameter", "mass_per_length", "EA", "grid_ratio"):
        check_number(f"{prefix}.{name}", getattr(cable, name), minimum=0.0, strict=True)
    for name in ("Cdn", "Cdt", "Ca_normal", "Ca_tangential"):
        check_number(f"{prefix}.{name}", getattr(cable, name), minimum=0.0)


def validate_water(water: Water, prefix: str = "water") -> None:
    """Water: density > 0 (kg/m^3), gravity > 0 (m/s^2)."""
    check_number(f"{prefix}.density", water.density, minimum=0.0, strict=True)
    check_number(f"{prefix}.gravity", water.gravity, minimum=0.0, strict=True)


def validate_terminal(terminal: Any, prefix: str = "body") -> None:
    """Terminal at node 0.

    - :class:`PointBody`: mass > 0 (kg), volume >= 0 (m^3), added_mass_coeff >= 0,
      drag_coeff >= 0, ref_area >= 0 (m^2).
    - :class:`Anchor`: tension > 0 (N); elevation and azimuth finite (reported in
      degrees as ``body.elevation_deg`` / ``body.azimuth_deg``); velocity (3,) finite.
    - anything else: every array leaf finite.
    """
    if isinstance(terminal, PointBody):
        check_number(f"{prefix}.mass", terminal.mass, minimum=0.0, strict=True)
        for name in ("volume", "added_mass_coeff", "drag_coeff", "ref_area"):
            check_number(f"{prefix}.{name}", getattr(terminal, name), minimum=0.0)
    elif isinstance(terminal, Anchor):
        check_number(f"{prefix}.tension", terminal.tension, minimum=0.0, strict=True)
        for name in ("elevation", "azimuth"):
            value = getattr(terminal, name)
            if not is_traced(value):
                value = math.degrees(_scalar(f"{prefix}.{name}_deg", value))
            check_number(f"{prefix}.{name}_deg", value)
        check_array(f"{prefix}.velocity", terminal.velocity, shape=(3,))
    else:
        _validate_leaves(terminal, prefix)


def validate_ship(ship: ShipMotion, prefix: str = "ship") -> None:
    """Ship schedules: knot times strictly increasing, as many values as knots, every
    number finite; start_position (3,) finite; shape "linear" or "cosine"."""
    for times, values in (("speed_times", "speeds"), ("heading_times", "headings")):
        t = check_array(f"{prefix}.{times}", getattr(ship, times), shape=(None,),
                        increasing=True)
        v = check_array(f"{prefix}.{values}", getattr(ship, values), shape=(None,))
        if t is not None and v is not None and t.shape != v.shape:
            raise ConfigError(f"{prefix}.{values}", _plain(v),
                              f"must have as many entries as {prefix}.{times} "
                              f"({t.shape[0]}), got {v.shape[0]}")
    check_array(f"{prefix}.start_position", ship.start_position, shape=(3,))
    if ship.shape not in ("linear", "cosine"):
        raise ConfigError(f"{prefix}.interpolation", ship.shape, 'must be "linear" or "cosine"')


def validate_current(current: Any, prefix: str = "current") -> None:
    """Current: a :class:`UniformCurrent` velocity (3,) finite (m/s); for other
    current types every array leaf must be finite."""
    if isinstance(current, UniformCurrent):
        check_array(f"{prefix}.velocity", current.velocity_xyz, shape=(3,))
    else:
        _validate_leaves(current, prefix)


def _validate_leaves(tree: Any, prefix: str) -> None:
    """Every numeric leaf of a PyTree finite (names from the tree path)."""
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        if is_traced(leaf) or isinstance(leaf, str):
            continue
        arr = np.asarray(leaf)
        if arr.dtype.kind in "iuf" and not np.all(np.isfinite(arr)):
            name = prefix + "".join(
                f".{k.name}" if hasattr(k, "name") else f"[{getattr(k, 'idx', k)}]"
                for k in path)
            raise ConfigError(name, _plain(arr), "every entry must be a finite number")


def validate_system(system: TowSystem) -> TowSystem:
    """Check every concrete value of ``system``; returns it unchanged.

    Raises:
        ConfigError: the first invalid value, named like the TOML key
            (e.g. ``cable.length``), with the value and what is allowed.
    """
    validate_cable(system.cable)
    validate_water(system.water)
    validate_terminal(system.terminal)
    validate_ship(system.ship)
    validate_current(system.current)
    return system

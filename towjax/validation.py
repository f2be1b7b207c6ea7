"""Checks of the concrete values of a :class:`~towjax.system.TowSystem`.

:func:`validate_system` raises :class:`~towjax.errors.ConfigError` naming the
offending field with the dotted names of the TOML configuration
(``cable.length``, ``water.density``, ``body.mass``, ...; see :mod:`towjax.config`).
A :class:`~towjax.vehicle.Vehicle`'s fins are named ``body.fin[i].<key>``
(``body.fin[1].chord``), its stall angle ``body.fin[i].stall_angle_deg`` (in deg).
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
from typing import Any

import jax
import numpy as np

from towjax.cable import Cable
from towjax.checks import (  # noqa: F401 (the checks are part of this module's API)
    MAX_OUTPUT_BYTES,
    MAX_STEPS,
    SYMMETRY_RTOL,
    as_plain,
    as_scalar,
    check_array,
    check_integer,
    check_number,
    check_symmetric,
    is_traced,
    time_grid,
    validate_gauss_markov,
)
from towjax.currents import (
    GaussMarkovCurrent,
    LinearShearCurrent,
    PowerLawCurrent,
    SinusoidalCurrent,
    SumCurrent,
    TabulatedCurrent,
    UniformCurrent,
)
from towjax.errors import ConfigError
from towjax.schedules import Schedule
from towjax.ship import Heave, HeavingShip, ShipMotion, WaypointPath
from towjax.system import TowSystem
from towjax.terminals import Anchor, PointBody
from towjax.vehicle import HORIZONTAL, VERTICAL, Vehicle
from towjax.water import Water

__all__ = [
    "check_array",
    "check_integer",
    "check_number",
    "check_symmetric",
    "is_traced",
    "validate_cable",
    "validate_current",
    "validate_gauss_markov",
    "validate_heave",
    "validate_inputs",
    "validate_ship",
    "validate_system",
    "validate_terminal",
    "validate_vehicle",
    "validate_water",
]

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
    - :class:`~towjax.vehicle.Vehicle`: see :func:`validate_vehicle`.
    - :class:`Anchor`: tension > 0 (N); elevation and azimuth finite (reported in
      degrees as ``body.elevation_deg`` / ``body.azimuth_deg``); velocity (3,) finite.
    - anything else: every array leaf finite.
    """
    if isinstance(terminal, PointBody):
        check_number(f"{prefix}.mass", terminal.mass, minimum=0.0, strict=True)
        for name in ("volume", "added_mass_coeff", "drag_coeff", "ref_area"):
            check_number(f"{prefix}.{name}", getattr(terminal, name), minimum=0.0)
    elif isinstance(terminal, Vehicle):
        validate_vehicle(terminal, prefix)
    elif isinstance(terminal, Anchor):
        check_number(f"{prefix}.tension", terminal.tension, minimum=0.0, strict=True)
        for name in ("elevation", "azimuth"):
            value = getattr(terminal, name)
            if not is_traced(value):
                value = math.degrees(as_scalar(f"{prefix}.{name}_deg", value))
            check_number(f"{prefix}.{name}_deg", value)
        check_array(f"{prefix}.velocity", terminal.velocity, shape=(3,))
    else:
        _validate_leaves(terminal, prefix)


def validate_vehicle(vehicle: Vehicle, prefix: str = "body") -> None:
    """A towed vehicle (body axes x forward, z down, origin at the hull centre).

    - mass, hull_length, hull_diameter > 0 (kg, m); volume > 0 (m^3) if given;
      hull_axial_cd, hull_crossflow_cd >= 0;
    - tow_point (3,) finite and no farther than one hull length from the hull
      centre (m); cg, cb (3,) finite if given;
    - inertia (3, 3) symmetric positive definite (kg m^2) if given; added_mass
      (6, 6) symmetric if given, and then M_RB + M_A positive definite;
    - each fin ``body.fin[i]``: chord, span > 0 (m); position (3,) finite;
      orientation "horizontal" or "vertical"; thickness_ratio, lift_effectiveness,
      cd0 >= 0; oswald > 0; stall angle in (0, 90] deg; names unique.
    """
    for name in ("mass", "hull_length", "hull_diameter"):
        check_number(f"{prefix}.{name}", getattr(vehicle, name), minimum=0.0, strict=True)
    for name in ("hull_axial_cd", "hull_crossflow_cd"):
        check_number(f"{prefix}.{name}", getattr(vehicle, name), minimum=0.0)
    if vehicle.volume is not None:
        check_number(f"{prefix}.volume", vehicle.volume, minimum=0.0, strict=True)
    tow = check_array(f"{prefix}.tow_point", vehicle.tow_point, shape=(3,))
    if tow is not None and not is_traced(vehicle.hull_length):
        length = float(vehicle.hull_length)
        distance = float(np.linalg.norm(tow))
        if distance > length:
            raise ConfigError(f"{prefix}.tow_point", as_plain(tow),
                              f"is {distance:.4g} m from the hull centre, farther than one "
                              f"hull length ({length:g} m): body axes are x forward, z down, "
                              "origin at the hull centre")
    for name in ("cg", "cb"):
        if getattr(vehicle, name) is not None:
            check_array(f"{prefix}.{name}", getattr(vehicle, name), shape=(3,))
    if vehicle.inertia is not None:
        check_array(f"{prefix}.inertia", vehicle.inertia, shape=(3, 3))
        check_symmetric(f"{prefix}.inertia", vehicle.inertia, positive_definite=True)
    if vehicle.added_mass is not None:
        check_array(f"{prefix}.added_mass", vehicle.added_mass, shape=(6, 6))
        check_symmetric(f"{prefix}.added_mass", vehicle.added_mass)
    if vehicle.rigid_mass is not None:
        check_array(f"{prefix}.rigid_mass", vehicle.rigid_mass, shape=(6, 6))
        check_symmetric(f"{prefix}.rigid_mass", vehicle.rigid_mass, positive_definite=True)
    names: dict[str, int] = {}
    for i, fin in enumerate(vehicle.fins):
        f = f"{prefix}.fin[{i}]"
        if fin.orientation not in (HORIZONTAL, VERTICAL):
            raise ConfigError(f"{f}.orientation", fin.orientation,
                              f'must be "{HORIZONTAL}" or "{VERTICAL}"')
        for name in ("chord", "span", "oswald"):
            check_number(f"{f}.{name}", getattr(fin, name), minimum=0.0, strict=True)
        for name in ("thickness_ratio", "lift_effectiveness", "cd0"):
            check_number(f"{f}.{name}", getattr(fin, name), minimum=0.0)
        check_array(f"{f}.position", fin.position, shape=(3,))
        if not is_traced(fin.stall_angle):
            stall = math.degrees(as_scalar(f"{f}.stall_angle_deg", fin.stall_angle))
            check_number(f"{f}.stall_angle_deg", stall, minimum=0.0, strict=True)
            if stall > 90.0:
                raise ConfigError(f"{f}.stall_angle_deg", stall, "must be at most 90 deg")
        if fin.name in names:
            raise ConfigError(f"{f}.name", fin.name,
                              f"must be unique ({prefix}.fin[{names[fin.name]}] has the same "
                              "name)")
        names[fin.name] = i


def _validate_mass_matrix(vehicle: Vehicle, water: Water, prefix: str = "body") -> None:
    """M_RB + M_A positive definite when the added mass is given (strip theory always is)."""
    if vehicle.added_mass is None or is_traced(vehicle) or is_traced(water):
        return
    total = np.asarray(vehicle.mass_matrix(water), dtype=float)
    eig = np.linalg.eigvalsh(0.5 * (total + total.T))
    if not eig[0] > 0.0:
        raise ConfigError(f"{prefix}.added_mass", as_plain(np.asarray(vehicle.added_mass)),
                          "makes M_RB + M_A not positive definite (smallest eigenvalue "
                          f"{eig[0]:.4g}); the added mass of a body in an ideal fluid is "
                          "positive semi-definite")


def validate_inputs(terminal: Any, inputs: Any, prefix: str = "controls") -> Any:
    """Check a terminal's inputs against it; returns them unchanged.

    ``inputs`` is None, an array or a :class:`~towjax.schedules.Schedule`. For a
    :class:`~towjax.vehicle.Vehicle` there must be one input per movable fin
    (``Vehicle.control_names``); a schedule's knot times must be strictly increasing
    and its values (K, n) finite. Errors name ``controls`` (the count),
    ``controls.schedule`` (the knots) or ``controls.deflections`` (constant values).
    """
    if is_traced(inputs):
        return inputs
    if inputs is None:
        names = getattr(terminal, "control_names", ())
        if names:
            raise ConfigError(prefix, None, f"the vehicle needs {len(names)} deflection(s) "
                              f"({', '.join(names)}), in rad")
        return inputs
    if isinstance(inputs, Schedule):
        field = f"{prefix}.schedule"
        t = check_array(field, inputs.times, shape=(None,))
        if t is not None and np.any(np.diff(t) <= 0.0):
            raise ConfigError(field, as_plain(t), "knot times must be strictly increasing")
        v = check_array(field, inputs.values, shape=(None, None))
        if t is not None and v is not None and v.shape[0] != t.shape[0]:
            raise ConfigError(field, as_plain(v), f"needs one row of values per knot time "
                              f"({t.shape[0]}), got {v.shape[0]}")
        count = v.shape[1]
    else:
        v = check_array(f"{prefix}.deflections", inputs, shape=(None,)) \
            if np.size(inputs) else np.zeros(0)
        count = v.shape[0]
    if isinstance(terminal, Vehicle):
        names = terminal.control_names
        if count != len(names):
            raise ConfigError(prefix, count,
                              f"gives {count} deflection(s), but the vehicle has {len(names)} "
                              "movable fin(s)" + (f" ({', '.join(names)})" if names else ""))
    elif count:  # a point body or an anchor has no inputs: they would be ignored
        raise ConfigError(prefix, count, f"gives {count} input(s), but a "
                          f"{type(terminal).__name__} takes none (only a vehicle's movable "
                          "fins take deflections)")
    return inputs


def validate_ship(ship: Any, prefix: str = "ship") -> None:
    """The ship model.

    - :class:`ShipMotion`: knot times strictly increasing, as many values as knots,
      every number finite; start_position (3,) finite; shape "linear" or "cosine".
    - :class:`~towjax.ship.WaypointPath`: waypoints (K, 2) finite with K >= 2, no
      two consecutive ones equal; speed > 0 (m/s); dt > 0 (s); headings, track and
      start_position finite.
    - :class:`~towjax.ship.HeavingShip`: its ship as above and its heave
      (:func:`validate_heave`, named ``ship.heave_*``).
    - anything else: every array leaf finite.
    """
    if isinstance(ship, HeavingShip):
        validate_ship(ship.ship, prefix)
        validate_heave(ship.heave, prefix)
        return
    if isinstance(ship, WaypointPath):
        wp = check_array(f"{prefix}.waypoints", ship.waypoints, shape=(None, 2))
        if wp is not None:
            if wp.shape[0] < 2:
                raise ConfigError(f"{prefix}.waypoints", as_plain(wp),
                                  "needs at least two waypoints [x, y] (m)")
            same = np.flatnonzero(np.all(np.diff(wp, axis=0) == 0.0, axis=1))
            if same.size:
                i = int(same[0])
                raise ConfigError(f"{prefix}.waypoints", as_plain(wp),
                                  f"waypoints [{i}] and [{i + 1}] are the same point")
        check_number(f"{prefix}.speed", ship.speed, minimum=0.0, strict=True)
        check_number(f"{prefix}.dt", ship.dt, minimum=0.0, strict=True)
        check_array(f"{prefix}.headings", ship.headings, shape=(None,))
        check_array(f"{prefix}.track", ship.track, shape=(None, 2))
        check_array(f"{prefix}.start_position", ship.start_position, shape=(3,))
        return
    if not isinstance(ship, ShipMotion):
        _validate_leaves(ship, prefix)
        return
    for times, values in (("speed_times", "speeds"), ("heading_times", "headings")):
        t = check_array(f"{prefix}.{times}", getattr(ship, times), shape=(None,),
                        increasing=True)
        v = check_array(f"{prefix}.{values}", getattr(ship, values), shape=(None,))
        if t is not None and v is not None and t.shape != v.shape:
            raise ConfigError(f"{prefix}.{values}", as_plain(v),
                              f"must have as many entries as {prefix}.{times} "
                              f"({t.shape[0]}), got {v.shape[0]}")
    check_array(f"{prefix}.start_position", ship.start_position, shape=(3,))
    if ship.shape not in ("linear", "cosine"):
        raise ConfigError(f"{prefix}.interpolation", ship.shape, 'must be "linear" or "cosine"')


def validate_heave(heave: Heave, prefix: str = "ship") -> None:
    """Heave of the tow point: amplitudes (n,) finite (m), periods (n,) > 0 (s),
    phases (n,) finite (rad), start finite (s), ramp >= 0 (s); named
    ``ship.heave_amplitude``, ``ship.heave_period_s``, ``ship.heave_phase_deg``,
    ``ship.heave_start_s``, ``ship.heave_ramp_s``."""
    a = check_array(f"{prefix}.heave_amplitude", _atleast_1d(heave.amplitudes),
                    shape=(None,))
    p = check_array(f"{prefix}.heave_period_s", _atleast_1d(heave.periods), shape=(None,))
    f = check_array(f"{prefix}.heave_phase_deg", _atleast_1d(heave.phases), shape=(None,))
    if p is not None and np.any(p <= 0.0):
        raise ConfigError(f"{prefix}.heave_period_s", as_plain(p), "every period must be > 0 (s)")
    for name, arr in (("heave_period_s", p), ("heave_phase_deg", f)):
        if a is not None and arr is not None and arr.shape != a.shape:
            raise ConfigError(f"{prefix}.{name}", as_plain(arr),
                              f"must have as many entries as {prefix}.heave_amplitude "
                              f"({a.shape[0]}), got {arr.shape[0]}")
    check_number(f"{prefix}.heave_start_s", heave.start)
    check_number(f"{prefix}.heave_ramp_s", heave.ramp, minimum=0.0)


def _atleast_1d(value: Any) -> Any:
    """``value`` with at least one dimension (tracers untouched)."""
    return value if is_traced(value) else np.atleast_1d(np.asarray(value))


def _check_profile(profile: Any, prefix: str) -> None:
    if profile is None:
        return
    if not isinstance(profile, UniformCurrent | LinearShearCurrent | PowerLawCurrent
                      | TabulatedCurrent):
        raise ConfigError(f"{prefix}.type", type(profile).__name__,
                          "a depth profile must be a uniform, shear, power_law or table "
                          "current")
    validate_current(profile, prefix)


def validate_current(current: Any, prefix: str = "current") -> None:
    """The current model (names as in the ``[current]`` TOML section).

    - :class:`UniformCurrent`: velocity (3,) finite (m/s).
    - :class:`~towjax.currents.LinearShearCurrent`: surface_velocity, shear (2,)
      finite; depth_limit > 0 (m; inf allowed).
    - :class:`~towjax.currents.PowerLawCurrent`: surface_velocity (2,) finite;
      seabed_depth > 0 (m); exponent > 0.
    - :class:`~towjax.currents.TabulatedCurrent`: depths (K,) finite and strictly
      increasing; velocities (K, 2) finite.
    - :class:`~towjax.currents.GaussMarkovCurrent`: dt > 0 (s); speeds, directions
      (M,) finite and of equal length; profile (``current.profile``) a valid depth
      model or None.
    - :class:`~towjax.currents.SinusoidalCurrent`: amplitudes (n, 2), periods (n,)
      > 0 (s), phases (n,) finite; base (``current.base``) and profile valid.
    - :class:`~towjax.currents.SumCurrent`: each component (``current.components[i]``).
    - anything else: every array leaf finite.
    """
    if isinstance(current, UniformCurrent):
        check_array(f"{prefix}.velocity", current.velocity_xyz, shape=(3,))
    elif isinstance(current, LinearShearCurrent):
        check_array(f"{prefix}.surface_velocity", current.surface_velocity, shape=(2,))
        check_array(f"{prefix}.shear", current.shear, shape=(2,))
        limit = current.depth_limit
        if not is_traced(limit):
            v = as_scalar(f"{prefix}.depth_limit", limit)
            if math.isnan(v) or not v > 0.0:
                raise ConfigError(f"{prefix}.depth_limit", limit,
                                  "must be a number > 0 (m; inf for no limit)")
    elif isinstance(current, PowerLawCurrent):
        check_array(f"{prefix}.surface_velocity", current.surface_velocity, shape=(2,))
        check_number(f"{prefix}.seabed_depth", current.seabed_depth, minimum=0.0, strict=True)
        check_number(f"{prefix}.exponent", current.exponent, minimum=0.0, strict=True)
    elif isinstance(current, TabulatedCurrent):
        d = check_array(f"{prefix}.depths", _atleast_1d(current.depths), shape=(None,),
                        increasing=True)
        v = check_array(f"{prefix}.velocities", current.velocities, shape=(None, 2))
        if d is not None and v is not None and v.shape[0] != d.shape[0]:
            raise ConfigError(f"{prefix}.velocities", as_plain(v),
                              f"needs one [ux, uy] row per depth ({d.shape[0]}), got "
                              f"{v.shape[0]}")
    elif isinstance(current, GaussMarkovCurrent):
        check_number(f"{prefix}.dt_s", current.dt, minimum=0.0, strict=True)
        s = check_array(f"{prefix}.speeds", current.speeds, shape=(None,))
        b = check_array(f"{prefix}.directions", current.directions, shape=(None,))
        if s is not None and b is not None and s.shape != b.shape:
            raise ConfigError(f"{prefix}.directions", as_plain(b),
                              f"must have as many entries as {prefix}.speeds ({s.shape[0]})")
        _check_profile(current.profile, f"{prefix}.profile")
    elif isinstance(current, SinusoidalCurrent):
        a = check_array(f"{prefix}.amplitudes", current.amplitudes, shape=(None, 2))
        p = check_array(f"{prefix}.periods_s", _atleast_1d(current.periods),
                        shape=(None,))
        f = check_array(f"{prefix}.phases_deg", _atleast_1d(current.phases), shape=(None,))
        if p is not None and np.any(p <= 0.0):
            raise ConfigError(f"{prefix}.periods_s", as_plain(p), "every period must be > 0 (s)")
        for name, arr in (("periods_s", p), ("phases_deg", f)):
            if a is not None and arr is not None and arr.shape[0] != a.shape[0]:
                raise ConfigError(f"{prefix}.{name}", as_plain(arr),
                                  f"needs one entry per row of {prefix}.amplitudes "
                                  f"({a.shape[0]}), got {arr.shape[0]}")
        if current.base is not None:
            validate_current(current.base, f"{prefix}.base")
        _check_profile(current.profile, f"{prefix}.profile")
    elif isinstance(current, SumCurrent):
        for i, c in enumerate(current.components):
            validate_current(c, f"{prefix}.components[{i}]")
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
            raise ConfigError(name, as_plain(arr), "every entry must be a finite number")


def validate_system(system: TowSystem) -> TowSystem:
    """Check every concrete value of ``system``; returns it unchanged.

    Raises:
        ConfigError: the first invalid value, named like the TOML key
            (e.g. ``cable.length``), with the value and what is allowed.
    """
    validate_cable(system.cable)
    validate_water(system.water)
    validate_terminal(system.terminal)
    if isinstance(system.terminal, Vehicle):
        _validate_mass_matrix(system.terminal, system.water)
    validate_ship(system.ship)
    validate_current(system.current)
    return system

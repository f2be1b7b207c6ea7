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

from typing import Any

import numpy as np

from towjax.cable import Cable
from towjax.checks import (  # noqa: F401 (the checks are part of this module's API)
    MAX_OUTPUT_BYTES,
    MAX_STEPS,
    SYMMETRY_RTOL,
    as_plain,
    as_scalar,
    atleast_1d,
    check_array,
    check_finite_leaves,
    check_integer,
    check_number,
    check_symmetric,
    is_traced,
    time_grid,
    validate_gauss_markov,
)
from towjax.currents import AbstractCurrent
from towjax.errors import ConfigError
from towjax.schedules import Schedule
from towjax.ship import AbstractShip, Heave
from towjax.system import TowSystem
from towjax.terminals import AbstractTerminal
from towjax.vehicle import Vehicle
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


def validate_terminal(terminal: Any, prefix: str = "body", water: Water | None = None
                      ) -> None:
    """The terminal at node 0: an :class:`~towjax.terminals.AbstractTerminal`, checked by
    its own ``check`` (:meth:`PointBody.check <towjax.terminals.PointBody.check>`,
    :meth:`Vehicle.check <towjax.vehicle.Vehicle.check>`, ...; with ``water`` also the
    checks that need it)."""
    if not isinstance(terminal, AbstractTerminal):
        raise ConfigError(f"{prefix}.type", type(terminal).__name__,
                          "must be a terminal (a subclass of towjax.terminals.AbstractTerminal: "
                          "PointBody, Vehicle, Anchor, ...)")
    terminal.check(prefix, water)


def validate_vehicle(vehicle: Vehicle, prefix: str = "body", water: Water | None = None) -> None:
    """A towed vehicle: :meth:`Vehicle.check <towjax.vehicle.Vehicle.check>`."""
    vehicle.check(prefix, water)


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
        names = terminal.control_names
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
    names = terminal.control_names
    if names:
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
    """The ship model: an :class:`~towjax.ship.AbstractShip`, checked by its own ``check``
    (:class:`~towjax.ship.ShipMotion`: knots increasing, as many values as knots;
    :class:`~towjax.ship.WaypointPath`: at least two distinct consecutive waypoints,
    speed and dt > 0; :class:`~towjax.ship.HeavingShip`: its ship and its heave,
    named ``ship.heave_*``; every number finite)."""
    if not isinstance(ship, AbstractShip):
        raise ConfigError(f"{prefix}.type", type(ship).__name__,
                          "must be a ship model (a subclass of towjax.ship.AbstractShip: "
                          "ShipMotion, WaypointPath, HeavingShip)")
    ship.check(prefix)


def validate_heave(heave: Heave, prefix: str = "ship") -> None:
    """Heave of the tow point: :meth:`towjax.ship.Heave.check`."""
    heave.check(prefix)


def validate_current(current: Any, prefix: str = "current") -> None:
    """The current model: an :class:`~towjax.currents.AbstractCurrent`, checked by its own
    ``check`` (names as in the ``[current]`` TOML section)."""
    if not isinstance(current, AbstractCurrent):
        raise ConfigError(f"{prefix}.type", type(current).__name__,
                          "must be a current model (a subclass of "
                          "towjax.currents.AbstractCurrent)")
    current.check(prefix)


def validate_system(system: TowSystem) -> TowSystem:
    """Check every concrete value of ``system``; returns it unchanged.

    Raises:
        ConfigError: the first invalid value, named like the TOML key
            (e.g. ``cable.length``), with the value and what is allowed.
    """
    validate_cable(system.cable)
    validate_water(system.water)
    validate_terminal(system.terminal, water=system.water)
    validate_ship(system.ship)
    validate_current(system.current)
    return system

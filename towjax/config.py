"""Run configurations from TOML files.

A configuration file describes one run: the system (cable, water, body, ship,
current), the time stepping and the output. Units are SI throughout (angles in
degrees where the key says ``_deg``, times in s). Every section and key is
optional; a missing one takes the default of the corresponding towjax dataclass
(:class:`~towjax.cable.Cable`, :class:`~towjax.water.Water`,
:class:`~towjax.terminals.PointBody`, :class:`~towjax.ship.ShipMotion`,
:class:`~towjax.solver.NewtonOptions`, :class:`RunConfig`). Unknown sections or
keys, values of the wrong type and out-of-range values raise
:class:`~towjax.errors.ConfigError` naming the key (``cable.length``), the value
and what is allowed.

Sections and keys::

    [cable]       length (m), diameter (m), mass_per_length (kg/m, in air), EA (N),
                  Cdn, Cdt, Ca_normal, Ca_tangential, n_segments (integer >= 2),
                  grid_ratio (ds_{j+1}/ds_j from the body toward the ship)
    [water]       density (kg/m^3), gravity (m/s^2)
    [body]        type = "point" (default) or "anchor"
                  point:  mass (kg), volume (m^3), added_mass_coeff, drag_coeff,
                          ref_area (m^2), sphere_diameter (m)
                  anchor: tension (N), elevation_deg, azimuth_deg (steady end values)
    [ship]        speed (m/s), heading_deg (from +X toward +Y, i.e. to starboard),
                  speed_schedule = [[t_s, speed_m_s], ...] (knots; overrides speed),
                  interpolation = "linear" | "cosine" (speed and heading schedules),
                  turn_rate_deg_s, turn_start_s, turn_end_s (a turn, + to starboard),
                  start_position = [x, y, z] (m, Z down)
    [current]     velocity = [Ux, Uy, Uz] (m/s, uniform, inertial X, Y, Z-down)
    [simulation]  dt (s), t_end (s), output_interval (s), scheme = "box" |
                  "generalized_alpha", rho_inf (generalized-alpha only, in [0, 1]),
                  newton_tol, max_newton_iterations
    [output]      directory (where ``towjax run`` writes when --out is not given),
                  plots (bool), snapshot_times = [t_s, ...] (cable-shape plot)

Choices where the keys interact:

- ``sphere_diameter`` d sets ``volume = 4/3 pi (d/2)^3`` and ``ref_area = pi (d/2)^2``
  for whichever of the two is not given; giving it together with *both* is an
  error (it would have no effect).
- ``speed_schedule`` holds the speed constant before its first and after its last
  knot; when it is given, ``speed`` is ignored.
- The turn is a heading ramp from ``heading_deg`` at ``turn_start_s`` (default 0)
  to ``heading_deg + turn_rate_deg_s (turn_end_s - turn_start_s)`` at
  ``turn_end_s`` (default: never ends). With ``interpolation = "cosine"`` the ramp
  is a cosine blend (``turn_rate_deg_s`` is then the mean rate) and ``turn_end_s``
  is required.
- Relative paths (``output.directory``) are relative to the current directory.
"""

import dataclasses
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from towjax.cable import Cable
from towjax.currents import UniformCurrent
from towjax.errors import ConfigError
from towjax.schemes import BoxScheme, GeneralizedAlpha, Scheme
from towjax.ship import ShipMotion
from towjax.solver import NewtonOptions
from towjax.system import TowSystem
from towjax.terminals import Anchor, PointBody
from towjax.validation import validate_system
from towjax.water import Water

__all__ = ["OutputSettings", "RunConfig", "config_from_dict", "load_config", "make_scheme"]

#: Turn end used when ``turn_end_s`` is not given (s): the turn never ends.
OPEN_TURN_END_S = 1.0e9


@dataclasses.dataclass(frozen=True)
class OutputSettings:
    """What ``towjax run`` writes.

    Attributes:
        directory: output directory (None: the command line must give ``--out``).
        plots: write the PNG figures.
        snapshot_times: times (s) of the cable shapes in ``cable_snapshots.png``
            (None: a few evenly spaced output times).
    """

    directory: str | None = None
    plots: bool = True
    snapshot_times: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One run: the system, its time stepping and its output.

    Attributes:
        system: the :class:`~towjax.system.TowSystem`.
        dt: time step, s.
        t_end: duration, s (a whole multiple of ``output_interval``).
        output_interval: spacing of stored snapshots, s (a multiple of ``dt``;
            None: every step).
        scheme: :class:`~towjax.schemes.BoxScheme` or
            :class:`~towjax.schemes.GeneralizedAlpha`.
        newton: :class:`~towjax.solver.NewtonOptions` of the time steps.
        output: :class:`OutputSettings`.
        source: the file the configuration was read from, if any.

    The time settings are checked on construction (also by ``dataclasses.replace``),
    with the TOML names (``simulation.dt``, ...).
    """

    system: TowSystem = dataclasses.field(default_factory=TowSystem)
    dt: float = 0.1
    t_end: float = 100.0
    output_interval: float | None = None
    scheme: Scheme = dataclasses.field(default_factory=BoxScheme)
    newton: NewtonOptions = dataclasses.field(default_factory=NewtonOptions)
    output: OutputSettings = dataclasses.field(default_factory=OutputSettings)
    source: str | None = None

    def __post_init__(self):
        _check_time_settings(self.dt, self.t_end, self.output_interval)

    @property
    def n_outputs(self) -> int:
        """Number of stored snapshots after the initial one."""
        return int(round(self.t_end / (self.output_interval or self.dt)))

    def settings(self) -> dict[str, Any]:
        """The time-stepping settings as a JSON-ready dict (SI units)."""
        return {
            "dt_s": float(self.dt), "t_end_s": float(self.t_end),
            "output_interval_s": float(self.output_interval or self.dt),
            "scheme": self.scheme.name,
            "rho_inf": float(self.scheme.rho_inf) if isinstance(self.scheme, GeneralizedAlpha)
            else None,
            "newton_tol": float(self.newton.tol),
            "max_newton_iterations": int(self.newton.max_iterations),
            "n_segments": int(self.system.cable.n_segments),
        }


def _check_time_settings(dt: float, t_end: float, output_interval: float | None) -> None:
    """dt > 0, t_end > 0, output_interval a multiple of dt, t_end a multiple of it."""
    for name, v in (("dt", dt), ("t_end", t_end), ("output_interval", output_interval)):
        if v is None and name == "output_interval":
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or not v > 0.0:
            raise ConfigError(f"simulation.{name}", v, "must be a finite number > 0 (s)")
    interval = dt if output_interval is None else output_interval
    every = round(interval / dt)
    if every < 1 or abs(every * dt - interval) > 1e-9 * interval:
        raise ConfigError("simulation.output_interval", output_interval,
                          f"must be a whole multiple of simulation.dt = {dt:g} s")
    n_out = round(t_end / interval)
    if n_out < 1 or abs(n_out * interval - t_end) > 1e-9 * t_end:
        raise ConfigError("simulation.t_end", t_end,
                          f"must be a whole multiple of the output interval {interval:g} s")


def make_scheme(name: str, rho_inf: float | None = None, *, field: str = "simulation.scheme",
                rho_field: str = "simulation.rho_inf") -> Scheme:
    """The time scheme called ``name`` ("box" or "generalized_alpha").

    Args:
        name: scheme name.
        rho_inf: spectral radius at infinite frequency for generalized-alpha, in
            [0, 1] (None: the default of :class:`~towjax.schemes.GeneralizedAlpha`);
            must be None for the box scheme.
        field, rho_field: names of the two settings in error messages.
    """
    if name == "box":
        if rho_inf is not None:
            raise ConfigError(rho_field, rho_inf, 'applies only to scheme = "generalized_alpha"')
        return BoxScheme()
    if name == "generalized_alpha":
        if rho_inf is None:
            return GeneralizedAlpha()
        if isinstance(rho_inf, bool) or not isinstance(rho_inf, int | float) \
                or not math.isfinite(rho_inf) or not 0.0 <= rho_inf <= 1.0:
            raise ConfigError(rho_field, rho_inf, "must be a number in [0, 1]")
        return GeneralizedAlpha(rho_inf=float(rho_inf))
    raise ConfigError(field, name, 'must be "box" or "generalized_alpha"')


# ----------------------------------------------------------------------------------------
# Parsing helpers


def _default(cls: type, name: str) -> Any:
    """The dataclass default of ``cls.name``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()


def _type_name(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


class _Section:
    """One TOML table: typed accessors that name the key in every error."""

    def __init__(self, name: str, table: Any, allowed: tuple[str, ...]):
        if not isinstance(table, Mapping):
            raise ConfigError(name, table, f"must be a table ([{name}]), got a "
                              f"{_type_name(table)}")
        self.name, self.table = name, dict(table)
        for key in self.table:
            if key not in allowed:
                raise ConfigError(f"{name}.{key}", self.table[key],
                                  f"unknown key in [{name}]; allowed keys: "
                                  + ", ".join(allowed))

    def field(self, key: str) -> str:
        return f"{self.name}.{key}"

    def has(self, key: str) -> bool:
        return key in self.table

    def number(self, key: str, default: Any = None, *, minimum: float | None = None,
               strict: bool = False, maximum: float | None = None) -> Any:
        """A finite float (TOML integer or float), optionally bounded; ``default`` if absent."""
        if key not in self.table:
            return default
        return _number(self.field(key), self.table[key], minimum=minimum, strict=strict,
                       maximum=maximum)

    def integer(self, key: str, default: Any = None, *, minimum: int | None = None) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(self.field(key), v,
                              f"expected an integer, got a {_type_name(v)}")
        if minimum is not None and v < minimum:
            raise ConfigError(self.field(key), v, f"must be an integer >= {minimum}")
        return v

    def boolean(self, key: str, default: Any = None) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if not isinstance(v, bool):
            raise ConfigError(self.field(key), v, f"expected a boolean, got a {_type_name(v)}")
        return v

    def string(self, key: str, default: Any = None, choices: tuple[str, ...] | None = None
               ) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if not isinstance(v, str):
            raise ConfigError(self.field(key), v, f"expected a string, got a {_type_name(v)}")
        if choices is not None and v not in choices:
            raise ConfigError(self.field(key), v,
                              "must be one of " + ", ".join(f'"{c}"' for c in choices))
        return v

    def vector(self, key: str, default: Any = None, length: int | None = None,
               minimum: float | None = None) -> Any:
        """A list of finite numbers (of ``length`` entries if given)."""
        if key not in self.table:
            return default
        v = self.table[key]
        f = self.field(key)
        if not isinstance(v, list):
            raise ConfigError(f, v, f"expected an array of numbers, got a {_type_name(v)}")
        if length is not None and len(v) != length:
            raise ConfigError(f, v, f"expected an array of {length} numbers, got {len(v)}")
        if length is None and not v:
            raise ConfigError(f, v, "expected a non-empty array of numbers")
        return [_number(f"{f}[{i}]", x, minimum=minimum) for i, x in enumerate(v)]


def _number(field: str, v: Any, *, minimum: float | None = None, strict: bool = False,
            maximum: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(field, v, f"expected a number, got a {_type_name(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(field, v, "must be a finite number")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise ConfigError(field, v, f"must be a finite number {'>' if strict else '>='} "
                          f"{minimum:g}")
    if maximum is not None and v > maximum:
        raise ConfigError(field, v, f"must be a finite number <= {maximum:g}")
    return v


# ----------------------------------------------------------------------------------------
# Sections

_CABLE_KEYS = ("length", "diameter", "mass_per_length", "EA", "Cdn", "Cdt", "Ca_normal",
               "Ca_tangential", "n_segments", "grid_ratio")
_WATER_KEYS = ("density", "gravity")
_POINT_KEYS = ("type", "mass", "volume", "added_mass_coeff", "drag_coeff", "ref_area",
               "sphere_diameter")
_ANCHOR_KEYS = ("type", "tension", "elevation_deg", "azimuth_deg")
_SHIP_KEYS = ("speed", "heading_deg", "speed_schedule", "interpolation", "turn_rate_deg_s",
              "turn_start_s", "turn_end_s", "start_position")
_CURRENT_KEYS = ("velocity",)
_SIMULATION_KEYS = ("dt", "t_end", "output_interval", "scheme", "rho_inf", "newton_tol",
                    "max_newton_iterations")
_OUTPUT_KEYS = ("directory", "plots", "snapshot_times")
SECTIONS = ("cable", "water", "body", "ship", "current", "simulation", "output")


def _cable(sec: _Section) -> Cable:
    kw: dict[str, Any] = {}
    for key in ("length", "diameter", "mass_per_length", "EA", "grid_ratio"):
        kw[key] = sec.number(key, _default(Cable, key), minimum=0.0, strict=True)
    for key in ("Cdn", "Cdt", "Ca_normal", "Ca_tangential"):
        kw[key] = sec.number(key, _default(Cable, key), minimum=0.0)
    kw["n_segments"] = sec.integer("n_segments", _default(Cable, "n_segments"), minimum=2)
    return Cable(**kw)


def _water(sec: _Section) -> Water:
    return Water(**{k: sec.number(k, _default(Water, k), minimum=0.0, strict=True)
                    for k in _WATER_KEYS})


def _body(table: Any) -> Any:
    kind = "point"
    if isinstance(table, Mapping) and "type" in table:
        kind = _Section("body", {"type": table["type"]}, ("type",)).string(
            "type", choices=("point", "anchor"))
    if kind == "anchor":
        sec = _Section("body", table, _ANCHOR_KEYS)
        return Anchor(
            tension=sec.number("tension", _default(Anchor, "tension"), minimum=0.0, strict=True),
            elevation=math.radians(sec.number("elevation_deg", 0.0)),
            azimuth=math.radians(sec.number("azimuth_deg", 0.0)))
    sec = _Section("body", table, _POINT_KEYS)
    kw: dict[str, Any] = {"mass": sec.number("mass", _default(PointBody, "mass"), minimum=0.0,
                                             strict=True)}
    for key in ("volume", "added_mass_coeff", "drag_coeff", "ref_area"):
        kw[key] = sec.number(key, None, minimum=0.0)
    d = sec.number("sphere_diameter", None, minimum=0.0, strict=True)
    if d is not None:
        if kw["volume"] is not None and kw["ref_area"] is not None:
            raise ConfigError("body.sphere_diameter", d,
                              "has no effect when body.volume and body.ref_area are both "
                              "given; give sphere_diameter or those two, not both")
        r = 0.5 * d
        if kw["volume"] is None:
            kw["volume"] = 4.0 / 3.0 * math.pi * r**3
        if kw["ref_area"] is None:
            kw["ref_area"] = math.pi * r**2
    kw = {k: (float(_default(PointBody, k)) if v is None else v) for k, v in kw.items()}
    return PointBody(**kw)


def _speed_schedule(sec: _Section) -> tuple[list[float], list[float]] | None:
    if not sec.has("speed_schedule"):
        return None
    f = sec.field("speed_schedule")
    rows = sec.table["speed_schedule"]
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f, rows, "expected a non-empty array of [t_s, speed_m_s] pairs")
    times, speeds = [], []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 2:
            raise ConfigError(f"{f}[{i}]", row, "expected a pair [t_s, speed_m_s]")
        times.append(_number(f"{f}[{i}][0]", row[0]))
        speeds.append(_number(f"{f}[{i}][1]", row[1], minimum=0.0))
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ConfigError(f, rows, "knot times (first entries) must be strictly increasing")
    return times, speeds


def _ship(sec: _Section) -> ShipMotion:
    shape = sec.string("interpolation", _default(ShipMotion, "shape"),
                       choices=("linear", "cosine"))
    speed = sec.number("speed", float(np.asarray(_default(ShipMotion, "speeds"))[0]),
                       minimum=0.0)
    schedule = _speed_schedule(sec)
    speed_times, speeds = schedule if schedule is not None else ([0.0], [speed])
    heading = math.radians(sec.number("heading_deg", 0.0))
    rate = sec.number("turn_rate_deg_s", None)
    if rate is None:
        for key in ("turn_start_s", "turn_end_s"):
            if sec.has(key):
                raise ConfigError(sec.field(key), sec.table[key],
                                  "only used together with ship.turn_rate_deg_s")
        heading_times, headings = [0.0], [heading]
    else:
        start = sec.number("turn_start_s", 0.0)
        end = sec.number("turn_end_s", None)
        if end is None:
            if shape == "cosine":
                raise ConfigError("ship.turn_end_s", None,
                                  'required when ship.interpolation = "cosine"')
            end = OPEN_TURN_END_S
        if not end > start:
            raise ConfigError("ship.turn_end_s", end,
                              f"must be later than ship.turn_start_s = {start:g} s")
        heading_times = [start, end]
        headings = [heading, heading + math.radians(rate) * (end - start)]
    start_position = sec.vector("start_position", [0.0, 0.0, 0.0], length=3)
    return ShipMotion(speed_times=jnp.asarray(speed_times, dtype=float),
                      speeds=jnp.asarray(speeds, dtype=float),
                      heading_times=jnp.asarray(heading_times, dtype=float),
                      headings=jnp.asarray(headings, dtype=float),
                      start_position=jnp.asarray(start_position, dtype=float), shape=shape)


def _current(sec: _Section) -> UniformCurrent:
    return UniformCurrent(jnp.asarray(sec.vector("velocity", [0.0, 0.0, 0.0], length=3),
                                      dtype=float))


def _output(sec: _Section) -> OutputSettings:
    times = sec.vector("snapshot_times", None, minimum=0.0)
    return OutputSettings(directory=sec.string("directory", None),
                          plots=sec.boolean("plots", True),
                          snapshot_times=None if times is None else tuple(times))


def config_from_dict(data: Mapping[str, Any], source: str | os.PathLike | None = None
                     ) -> RunConfig:
    """Build and validate a :class:`RunConfig` from a parsed TOML document.

    Args:
        data: mapping of section name -> table (as :func:`tomllib.load` returns).
        source: where ``data`` came from (recorded in the result).

    Raises:
        ConfigError: an unknown section or key, a value of the wrong type or out of
            range (named by its dotted key, e.g. ``cable.length``).
    """
    if not isinstance(data, Mapping):
        raise ConfigError("config", data, "must be a table of sections")
    for name, value in data.items():
        if name not in SECTIONS:
            what = "section" if isinstance(value, Mapping) else "top-level key"
            raise ConfigError(name, value, f"unknown {what}; allowed sections: "
                              + ", ".join(f"[{s}]" for s in SECTIONS))

    def section(name: str, keys: tuple[str, ...]) -> _Section:
        return _Section(name, data.get(name, {}), keys)

    cable = _cable(section("cable", _CABLE_KEYS))
    water = _water(section("water", _WATER_KEYS))
    body = _body(data.get("body", {}))
    ship = _ship(section("ship", _SHIP_KEYS))
    current = _current(section("current", _CURRENT_KEYS))
    system = validate_system(TowSystem(cable=cable, terminal=body, ship=ship, water=water,
                                       current=current))

    sim = section("simulation", _SIMULATION_KEYS)
    dt = sim.number("dt", _default(RunConfig, "dt"), minimum=0.0, strict=True)
    t_end = sim.number("t_end", _default(RunConfig, "t_end"), minimum=0.0, strict=True)
    interval = sim.number("output_interval", _default(RunConfig, "output_interval"),
                          minimum=0.0, strict=True)
    scheme = make_scheme(sim.string("scheme", "box"), sim.number("rho_inf", None))
    newton = NewtonOptions(
        tol=sim.number("newton_tol", _default(NewtonOptions, "tol"), minimum=0.0, strict=True),
        max_iterations=sim.integer("max_newton_iterations",
                                   _default(NewtonOptions, "max_iterations"), minimum=1))
    output = _output(section("output", _OUTPUT_KEYS))
    return RunConfig(system=system, dt=dt, t_end=t_end, output_interval=interval,
                     scheme=scheme, newton=newton, output=output,
                     source=None if source is None else str(source))


def _tomllib():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover (Python 3.10)
        try:
            import tomli as tomllib
        except ImportError as exc:
            raise ConfigError("config", "tomli", "reading TOML on Python < 3.11 needs the "
                              "'tomli' package (pip install tomli)") from exc
    return tomllib


def load_config(path: str | os.PathLike) -> RunConfig:
    """Read a TOML run configuration (see the module docstring for its keys).

    Raises:
        ConfigError: the file is missing or unreadable, is not valid TOML, or holds
            an invalid configuration.
    """
    p = Path(path)
    tomllib = _tomllib()
    if not p.is_file():
        raise ConfigError("config", str(path), "no such file" if not p.exists()
                          else "not a regular file")
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", str(path), f"not valid TOML: {exc}") from exc
    except OSError as exc:
        raise ConfigError("config", str(path), f"cannot be read: {exc.strerror}") from exc
    return config_from_dict(data, source=str(path))

"""The configuration's tables turned into towjax objects (cable, water, body, ship,
current, controls, controller, command, simulation, output), and
:func:`config_from_dict` / :func:`load_config` (the keys: :mod:`towjax.config`)."""

import dataclasses
import math
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from towjax import controller as ctl
from towjax import presets
from towjax.cable import Cable
from towjax.checks import as_array
from towjax.closed_loop import ControlLoop, SineDepthCommand
from towjax.config.keys import (
    ANCHOR_KEYS,
    CABLE_KEYS,
    CONTROLS_KEYS,
    CURRENT_TYPE_KEYS,
    CURRENT_TYPES,
    FIN_KEYS,
    FUZZY_KEYS,
    HEAVE_KEYS,
    HEAVE_SINE_KEYS,
    HEAVE_SPECTRUM_KEYS,
    MANOEUVRES,
    MAX_SEGMENTS,
    OPEN_TURN_END_S,
    OUTPUT_KEYS,
    PID_KEYS,
    POINT_KEYS,
    PROFILE_TYPES,
    SCHEDULE_KEYS,
    SECTIONS,
    SHIP_KEY_USE,
    SHIP_KEYS,
    SIMULATION_KEYS,
    SINE_KEYS,
    VEHICLE_KEYS,
    VEHICLE_PRESETS,
    WATER_KEYS,
)
from towjax.config.reader import Section, field_default, number, read_toml, type_name
from towjax.config.types import OutputSettings, RunConfig, make_scheme
from towjax.currents import (
    GaussMarkovCurrent,
    LinearShearCurrent,
    PowerLawCurrent,
    SinusoidalCurrent,
    TabulatedCurrent,
    UniformCurrent,
)
from towjax.errors import ConfigError
from towjax.schedules import Schedule
from towjax.ship import Heave, ShipMotion, WaypointPath, with_heave
from towjax.solver import NewtonOptions
from towjax.system import TowSystem
from towjax.terminals import Anchor, PointBody
from towjax.validation import check_symmetric, validate_inputs, validate_system
from towjax.vehicle import HORIZONTAL, VERTICAL, Fin, Vehicle
from towjax.water import Water


def _cable(sec: Section, vehicle: bool = False) -> Cable:
    """The cable; for a vehicle the default grid ratio is the paper preset's."""
    kw: dict[str, Any] = {}
    for key in ("length", "diameter", "mass_per_length", "EA", "grid_ratio"):
        kw[key] = sec.number(key, field_default(Cable, key), minimum=0.0, strict=True)
    for key in ("Cdn", "Cdt", "Ca_normal", "Ca_tangential"):
        kw[key] = sec.number(key, field_default(Cable, key), minimum=0.0)
    kw["n_segments"] = sec.integer("n_segments", field_default(Cable, "n_segments"), minimum=2,
                                   maximum=MAX_SEGMENTS)
    if vehicle and not sec.has("grid_ratio"):
        kw["grid_ratio"] = presets.paper_grid_ratio(kw["n_segments"])
    return Cable(**kw)


def _water(sec: Section) -> Water:
    return Water(**{k: sec.number(k, field_default(Water, k), minimum=0.0, strict=True)
                    for k in WATER_KEYS})


def _body_type(table: Any) -> str:
    """``body.type`` ("point" when not given)."""
    if isinstance(table, Mapping) and "type" in table:
        return Section("body", {"type": table["type"]}, ("type",)).string(
            "type", choices=("point", "anchor", "vehicle"))
    return "point"


def _body(table: Any, base_dir: Path | None = None) -> Any:
    kind = _body_type(table)
    if kind == "vehicle":
        return _vehicle(Section("body", table, VEHICLE_KEYS), base_dir)
    if kind == "anchor":
        sec = Section("body", table, ANCHOR_KEYS)
        return Anchor(
            tension=sec.number("tension", field_default(Anchor, "tension"), minimum=0.0,
                               strict=True),
            elevation=math.radians(sec.number("elevation_deg", 0.0)),
            azimuth=math.radians(sec.number("azimuth_deg", 0.0)))
    sec = Section("body", table, POINT_KEYS)
    kw: dict[str, Any] = {"mass": sec.number("mass", field_default(PointBody, "mass"), minimum=0.0,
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
    kw = {k: (float(field_default(PointBody, k)) if v is None else v) for k, v in kw.items()}
    return PointBody(**kw)


def _fin(sec: Section, index: int) -> Fin:
    """One ``[[body.fin]]`` table."""
    for key in ("chord", "span", "position"):
        if not sec.has(key):
            raise ConfigError(sec.field(key), None, "required in every [[body.fin]] table")
    kw: dict[str, Any] = {
        "chord": sec.number("chord", minimum=0.0, strict=True),
        "span": sec.number("span", minimum=0.0, strict=True),
        "position": jnp.asarray(sec.vector("position", length=3), dtype=float),
        "name": sec.string("name", f"fin{index}"),
        "orientation": sec.string("orientation", HORIZONTAL, choices=(HORIZONTAL, VERTICAL)),
        "movable": sec.boolean("movable", False),
    }
    for key in ("thickness_ratio", "lift_effectiveness", "cd0"):
        kw[key] = sec.number(key, field_default(Fin, key), minimum=0.0)
    kw["oswald"] = sec.number("oswald", field_default(Fin, "oswald"), minimum=0.0, strict=True)
    stall = sec.number("stall_angle_deg", None, minimum=0.0, strict=True, maximum=90.0)
    kw["stall_angle"] = field_default(Fin, "stall_angle") if stall is None else math.radians(stall)
    return Fin(**kw)


def _fins(sec: Section) -> tuple[Fin, ...] | None:
    """The ``[[body.fin]]`` tables (None when not given)."""
    if not sec.has("fin"):
        return None
    rows = sec.table["fin"]
    if not isinstance(rows, list) or not all(isinstance(r, Mapping) for r in rows):
        raise ConfigError("body.fin", rows, "expected [[body.fin]] tables (an array of "
                          f"tables), got a {type_name(rows)}")
    fins = tuple(_fin(Section(f"body.fin[{i}]", row, FIN_KEYS), i)
                 for i, row in enumerate(rows))
    seen: dict[str, int] = {}
    for i, f in enumerate(fins):
        if f.name in seen:
            raise ConfigError(f"body.fin[{i}].name", f.name,
                              f"must be unique (body.fin[{seen[f.name]}] has the same name)")
        seen[f.name] = i
    return fins


def _added_mass(sec: Section, base_dir: Path | None) -> Any:
    """``added_mass`` (6x6 list) or ``added_mass_file`` (.npz, key "added_mass"), or None."""
    if sec.has("added_mass") and sec.has("added_mass_file"):
        raise ConfigError("body.added_mass_file", sec.table["added_mass_file"],
                          "give body.added_mass or body.added_mass_file, not both")
    if sec.has("added_mass"):
        m = np.asarray(sec.matrix("added_mass", 6), dtype=float)
        check_symmetric("body.added_mass", m)
        return jnp.asarray(m)
    name = sec.string("added_mass_file", None)
    if name is None:
        return None
    field = "body.added_mass_file"
    path = Path(name)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(field, name, f"no such file: {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(field, name, f"cannot be read as an .npz file: {exc}") from exc
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ConfigError(field, name, 'must be an .npz file holding an array "added_mass" '
                          "(np.savez(path, added_mass=M))")
    with data:
        if "added_mass" not in data.files:
            raise ConfigError(field, name, 'the .npz file holds no array "added_mass" '
                              f"(it holds: {', '.join(data.files) or 'nothing'})")
        try:
            m = np.asarray(data["added_mass"])
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(field, name, f"cannot be read as an .npz file: {exc}") from exc
    if m.shape != (6, 6) or m.dtype.kind not in "iuf" or not np.all(np.isfinite(m)):
        raise ConfigError(field, name, '"added_mass" must be a 6x6 array of finite numbers, '
                          f"got shape {m.shape}")
    check_symmetric(field, m.astype(float))
    return jnp.asarray(m, dtype=float)


def _vehicle(sec: Section, base_dir: Path | None) -> Vehicle:
    """The towed vehicle of ``[body] type = "vehicle"`` (see the module docstring)."""
    preset = sec.string("preset", "paper", choices=VEHICLE_PRESETS)
    kw: dict[str, Any] = {}
    for key in ("mass", "hull_length", "hull_diameter"):
        kw[key] = sec.number(key, None, minimum=0.0, strict=True)
    kw["volume"] = sec.number("volume", None, minimum=0.0, strict=True)
    for key in ("hull_axial_cd", "hull_crossflow_cd"):
        kw[key] = sec.number(key, None, minimum=0.0)
    for key in ("tow_point", "cg", "cb"):
        v = sec.vector(key, None, length=3)
        kw[key] = None if v is None else jnp.asarray(v, dtype=float)
    inertia = sec.matrix("inertia", 3)
    if inertia is not None:
        check_symmetric("body.inertia", np.asarray(inertia, dtype=float))
        kw["inertia"] = jnp.asarray(inertia, dtype=float)
    kw["added_mass"] = _added_mass(sec, base_dir)
    kw["fins"] = _fins(sec)
    given = {k: v for k, v in kw.items() if v is not None}
    if kw["volume"] is not None:
        given["volume"] = jnp.asarray(kw["volume"], dtype=float)
    if preset == "paper":
        return dataclasses.replace(presets.paper_vehicle(), **given)
    for key in ("mass", "hull_length", "hull_diameter", "tow_point", "fin"):
        if not sec.has(key):
            raise ConfigError(f"body.{key}", None, 'required when body.preset = "none"'
                              + (" (fin = [] for a body without fins)" if key == "fin" else ""))
    return Vehicle(**given)


def _controls(sec: Section, terminal: Any, preset: str | None, shape: str) -> Any:
    """The inputs of ``[controls]`` (rad; an array or a Schedule), None without a vehicle."""
    if not isinstance(terminal, Vehicle):
        if sec.table:
            raise ConfigError("controls", sec.table,
                              'only a vehicle has controls (body.type = "vehicle")')
        return None
    names = terminal.control_names
    n = len(names)
    if not sec.table and n != 2:
        return jnp.zeros(n)
    if n != 2:
        raise ConfigError("controls", sec.table,
                          "gives the deflections of two movable fins (main wing and tail), "
                          f"but the vehicle has {n} movable fin(s)"
                          + (f" ({', '.join(names)})" if names else "")
                          + "; set movable = true on exactly two [[body.fin]] tables")
    defaults = presets.PAPER_DEFLECTIONS if preset == "paper" else (0.0, 0.0)
    if sec.has("schedule"):
        for key in ("delta_main_deg", "delta_tail_deg"):
            if sec.has(key):
                raise ConfigError(sec.field(key), sec.table[key],
                                  "give constant deflections or controls.schedule, not both")
        f = sec.field("schedule")
        rows = sec.table["schedule"]
        if not isinstance(rows, list) or not rows:
            raise ConfigError(f, rows, "expected a non-empty array of "
                              "[t_s, delta_main_deg, delta_tail_deg] rows")
        times, values = [], []
        for i, row in enumerate(rows):
            if not isinstance(row, list) or len(row) != 3:
                raise ConfigError(f"{f}[{i}]", row,
                                  "expected a row [t_s, delta_main_deg, delta_tail_deg]")
            times.append(number(f"{f}[{i}][0]", row[0]))
            values.append([number(f"{f}[{i}][{j}]", row[j]) for j in (1, 2)])
        inputs: Any = Schedule(times=jnp.asarray(times, dtype=float),
                               values=jnp.deg2rad(jnp.asarray(values, dtype=float)),
                               shape=shape)
    else:
        deg = [sec.number("delta_main_deg", defaults[0]),
               sec.number("delta_tail_deg", defaults[1])]
        inputs = jnp.deg2rad(jnp.asarray(deg, dtype=float))
    return validate_inputs(terminal, inputs)


def _speed_schedule(sec: Section) -> tuple[list[float], list[float]] | None:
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
        times.append(number(f"{f}[{i}][0]", row[0]))
        speeds.append(number(f"{f}[{i}][1]", row[1], minimum=0.0))
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ConfigError(f, rows, "knot times (first entries) must be strictly increasing")
    return times, speeds


def _manoeuvre(sec: Section) -> str:
    """``ship.manoeuvre``; by default "turn" when a turn key is given (the older form
    of a turn had no ``manoeuvre``), else "straight". Keys of other manoeuvres are
    errors."""
    turn = any(sec.has(k) for k in ("turn_rate_deg_s", "turn_radius_m", "turn_angle_deg"))
    default = "turn" if turn else "straight"
    kind = sec.string("manoeuvre", default, choices=MANOEUVRES)
    for key in sec.table:
        use = SHIP_KEY_USE[key]
        if use is not None and kind not in use:
            hint = ("; a turn is given by ship.turn_rate_deg_s or ship.turn_radius_m"
                    if kind == "straight" and key.startswith("turn_") else "")
            raise ConfigError(sec.field(key), sec.table[key],
                              f'not used with ship.manoeuvre = "{kind}" (it applies to '
                              + ", ".join(f'"{m}"' for m in use) + ")" + hint)
    return kind


def _required(sec: Section, key: str, kind: str, what: str) -> None:
    if not sec.has(key):
        raise ConfigError(sec.field(key), None,
                          f'required when ship.manoeuvre = "{kind}" ({what})')


def _numbers(sec: Section, key: str, default: Any = None, minimum: float | None = None,
             strict: bool = False) -> list[float] | None:
    """A number or a non-empty array of numbers, as a list."""
    if not sec.has(key):
        return default
    v = sec.table[key]
    if isinstance(v, list):
        values = sec.vector(key)
    else:
        values = [sec.number(key)]
    for i, x in enumerate(values):
        if minimum is not None and (x <= minimum if strict else x < minimum):
            name = sec.field(key) + (f"[{i}]" if isinstance(v, list) else "")
            raise ConfigError(name, x, f"must be a finite number {'>' if strict else '>='} "
                              f"{minimum:g}")
    return values


def _heave(sec: Section) -> Heave | None:
    """The tow point's heave (the ``heave_*`` keys), None without them."""
    if not any(sec.has(k) for k in HEAVE_KEYS):
        return None
    start = sec.number("heave_start_s", 0.0)
    ramp = sec.number("heave_ramp_s", 0.0, minimum=0.0)
    sine = [k for k in HEAVE_SINE_KEYS if sec.has(k)]
    spectrum = [k for k in HEAVE_SPECTRUM_KEYS if sec.has(k)]
    if sine and spectrum:
        raise ConfigError(sec.field(spectrum[0]), sec.table[spectrum[0]],
                          "give the heave as sinusoids (heave_amplitude, heave_period_s, "
                          "heave_phase_deg) or as a spectrum (heave_spectrum, heave_hs, "
                          f"heave_tp_s, ...), not both (ship.{sine[0]} is given)")
    if spectrum:
        kind = sec.string("heave_spectrum", None, choices=("jonswap", "pierson_moskowitz"))
        if kind is None:
            raise ConfigError("ship.heave_spectrum", None,
                              f'required with ship.{spectrum[0]} ("jonswap" or '
                              '"pierson_moskowitz")')
        for key in ("heave_hs", "heave_tp_s"):
            if not sec.has(key):
                raise ConfigError(sec.field(key), None, "required with ship.heave_spectrum")
        if kind != "jonswap" and sec.has("heave_gamma"):
            raise ConfigError("ship.heave_gamma", sec.table["heave_gamma"],
                              'applies only to heave_spectrum = "jonswap"')
        import jax

        seed = sec.integer("heave_seed", 0, minimum=0)
        return Heave.from_spectrum(
            jax.random.PRNGKey(seed), hs=sec.number("heave_hs", minimum=0.0),
            tp=sec.number("heave_tp_s", minimum=0.0, strict=True), spectrum=kind,
            gamma=sec.number("heave_gamma", 3.3, minimum=1.0, maximum=10.0),
            n_components=sec.integer("heave_components", 32, minimum=1), start=start,
            ramp=ramp)
    if not sec.has("heave_amplitude") or not sec.has("heave_period_s"):
        missing = "heave_period_s" if sec.has("heave_amplitude") else "heave_amplitude"
        raise ConfigError(sec.field(missing), None, "required for a heave given as sinusoids "
                          "(heave_amplitude m, heave_period_s s, heave_phase_deg)")
    amp = _numbers(sec, "heave_amplitude")
    periods = _numbers(sec, "heave_period_s", minimum=0.0, strict=True)
    phases = _numbers(sec, "heave_phase_deg", [0.0] * len(amp))
    for key, values in (("heave_period_s", periods), ("heave_phase_deg", phases)):
        if len(values) != len(amp):
            raise ConfigError(sec.field(key), sec.table.get(key),
                              f"needs as many entries as ship.heave_amplitude ({len(amp)})")
    return Heave(amplitudes=jnp.asarray(amp, dtype=float),
                 periods=jnp.asarray(periods, dtype=float),
                 phases=jnp.deg2rad(jnp.asarray(phases, dtype=float)), start=start, ramp=ramp)


def _waypoints(sec: Section, t_end: float) -> WaypointPath:
    """``ship.manoeuvre = "waypoints"``."""
    kind = "waypoints"
    _required(sec, "waypoints", kind, "[[x, y], ...] in m, at least two")
    _required(sec, "turn_rate_deg_s", kind, "the largest turn rate, deg/s")
    f = sec.field("waypoints")
    rows = sec.table["waypoints"]
    if not isinstance(rows, list) or len(rows) < 2:
        raise ConfigError(f, rows, "expected an array of at least two [x, y] points (m)")
    points = []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 2:
            raise ConfigError(f"{f}[{i}]", row, "expected a point [x, y] (m)")
        points.append([number(f"{f}[{i}][{j}]", row[j]) for j in (0, 1)])
    for i in range(len(points) - 1):
        if points[i] == points[i + 1]:
            raise ConfigError(f, rows, f"waypoints [{i}] and [{i + 1}] are the same point")
    speed = sec.number("speed", float(np.asarray(field_default(ShipMotion, "speeds"))[0]),
                       minimum=0.0, strict=True)
    rate = math.radians(sec.number("turn_rate_deg_s", minimum=0.0, strict=True))
    tc = sec.number("heading_time_constant_s", 10.0, minimum=0.0, strict=True)
    radius = sec.number("acceptance_radius_m", None, minimum=0.0, strict=True)
    dt = sec.number("path_dt_s", 0.5, minimum=0.0, strict=True)
    end = sec.number("path_t_end_s", t_end, minimum=0.0, strict=True)
    end = math.ceil(end / dt - 1e-9) * dt
    return WaypointPath.build(jnp.asarray(points, dtype=float), speed, t_end=end, dt=dt,
                              turn_rate_max=rate, time_constant=tc,
                              acceptance_radius=radius)


def _ship_interpolation(table: Any) -> str:
    """``ship.interpolation`` (also the interpolation of ``[controls]`` schedules)."""
    return Section("ship", table, SHIP_KEYS).string(
        "interpolation", field_default(ShipMotion, "shape"), choices=("linear", "cosine"))


def _ship(sec: Section, t_end: float = 100.0) -> Any:
    """The ship of ``[ship]``: a :class:`ShipMotion` (straight, turn, zigzag) or a
    :class:`WaypointPath`, wrapped in a :class:`HeavingShip` with ``heave_*`` keys.
    ``t_end`` (s) is the default end of a waypoint path's grid (the run's)."""
    kind = _manoeuvre(sec)
    shape = _ship_interpolation(sec.table)
    heave = _heave(sec)
    if kind == "waypoints":
        return with_heave(_waypoints(sec, t_end), heave)
    speed = sec.number("speed", float(np.asarray(field_default(ShipMotion, "speeds"))[0]),
                       minimum=0.0)
    schedule = _speed_schedule(sec)
    speed_times, speeds = schedule if schedule is not None else ([0.0], [speed])
    heading = math.radians(sec.number("heading_deg", 0.0))
    start_position = sec.vector("start_position", [0.0, 0.0, 0.0], length=3)
    heading_times, headings = [0.0], [heading]
    if kind == "turn" and (sec.has("turn_radius_m") or sec.has("turn_angle_deg")):
        for key in ("turn_rate_deg_s", "turn_end_s"):
            if sec.has(key):
                raise ConfigError(sec.field(key), sec.table[key],
                                  "give a turn as turn_radius_m and turn_angle_deg, or as "
                                  "turn_rate_deg_s (and turn_end_s), not both")
        for key in ("turn_radius_m", "turn_angle_deg"):
            if not sec.has(key):
                raise ConfigError(sec.field(key), None, "required with ship."
                                  + ("turn_angle_deg" if key == "turn_radius_m"
                                     else "turn_radius_m"))
        if schedule is not None:
            raise ConfigError("ship.speed_schedule", sec.table["speed_schedule"],
                              "a turn of given radius (ship.turn_radius_m) needs a constant "
                              "ship.speed")
        if not speed > 0.0:
            raise ConfigError("ship.speed", speed, "must be > 0 for a turn of given radius")
        m = ShipMotion.turn_by(speed, sec.number("turn_radius_m", minimum=0.0, strict=True),
                               math.radians(sec.number("turn_angle_deg")),
                               start=sec.number("turn_start_s", 0.0), heading=heading,
                               shape=shape)
        heading_times, headings = m.heading_times, m.headings
    elif kind == "turn":
        _required(sec, "turn_rate_deg_s", kind, "deg/s, + to starboard; or turn_radius_m "
                  "and turn_angle_deg")
        rate = sec.number("turn_rate_deg_s")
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
    elif kind == "zigzag":
        for key, what in (("zigzag_amplitude_deg", "deg, the heading deviation"),
                          ("turn_rate_deg_s", "deg/s, the rate of the reversals"),
                          ("zigzag_legs", "the number of legs"),
                          ("zigzag_leg_s", "s, the duration of a leg")):
            _required(sec, key, kind, what)
        amp = math.radians(sec.number("zigzag_amplitude_deg"))
        rate = math.radians(sec.number("turn_rate_deg_s", minimum=0.0, strict=True))
        legs = sec.integer("zigzag_legs", minimum=1)
        leg = sec.number("zigzag_leg_s", minimum=0.0, strict=True)
        if leg < 2.0 * abs(amp) / rate:
            raise ConfigError("ship.zigzag_leg_s", leg,
                              "must be at least the reversal turn 2 zigzag_amplitude_deg / "
                              f"turn_rate_deg_s = {2.0 * abs(amp) / rate:.4g} s")
        m = ShipMotion.zigzag(max(speed, 0.0), amp, rate, legs, leg,
                              start=sec.number("turn_start_s", 0.0), heading=heading,
                              shape=shape)
        heading_times, headings = m.heading_times, m.headings
    ship = ShipMotion(speed_times=as_array(speed_times), speeds=as_array(speeds),
                      heading_times=as_array(heading_times), headings=as_array(headings),
                      start_position=as_array(start_position), shape=shape)
    return with_heave(ship, heave)


def _kind(name: str, table: Any, choices: tuple[str, ...]) -> str:
    """``<name>.type`` (the first of ``choices`` when not given)."""
    if isinstance(table, Mapping) and "type" in table:
        return Section(name, {"type": table["type"]}, ("type",)).string("type", choices=choices)
    return choices[0]


def _gains(sec: Section, key: str, default: tuple[float, ...], strict: bool,
           what: str) -> tuple[float, ...]:
    """Three gains (> 0 if ``strict``, else >= 0)."""
    g = sec.vector(key, list(default), length=3)
    for i, v in enumerate(g):
        if (v <= 0.0) if strict else (v < 0.0):
            raise ConfigError(f"{sec.field(key)}[{i}]", v,
                              f"must be a finite gain {'>' if strict else '>='} 0 ({what})")
    return tuple(g)


def _command(table: Any) -> Any:
    """The commands (depth m, pitch rad) of ``[command]``."""
    kind = _kind("command", table, ("sine", "schedule"))
    if kind == "sine":
        sec = Section("command", table, SINE_KEYS)
        d = SineDepthCommand()
        return SineDepthCommand(
            h0=sec.number("h0", d.h0), amplitude=sec.number("amplitude_m", d.amplitude),
            period=sec.number("period_s", d.period, minimum=0.0, strict=True),
            start=sec.number("start_s", d.start),
            pitch=math.radians(sec.number("pitch_deg", math.degrees(d.pitch))))
    sec = Section("command", table, SCHEDULE_KEYS)
    shape = sec.string("interpolation", "linear", choices=("linear", "cosine"))
    f = sec.field("points")
    if not sec.has("points"):
        raise ConfigError(f, None, 'required when command.type = "schedule" '
                          "([[t_s, depth_m, pitch_deg], ...])")
    rows = sec.table["points"]
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f, rows, "expected a non-empty array of [t_s, depth_m, pitch_deg] "
                          "rows")
    times, values = [], []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 3:
            raise ConfigError(f"{f}[{i}]", row, "expected a row [t_s, depth_m, pitch_deg]")
        times.append(number(f"{f}[{i}][0]", row[0]))
        values.append([number(f"{f}[{i}][1]", row[1]),
                       math.radians(number(f"{f}[{i}][2]", row[2]))])
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ConfigError(f, rows, "knot times (first entries) must be strictly increasing")
    return Schedule(times=jnp.asarray(times, dtype=float),
                    values=jnp.asarray(values, dtype=float), shape=shape)


def _loop(data: Mapping[str, Any], terminal: Any) -> Any:
    """The :class:`~towjax.closed_loop.ControlLoop` of ``[controller]``/``[command]``, or None."""
    has_ctl, has_cmd = "controller" in data, "command" in data
    if not has_ctl and not has_cmd:
        return None
    table = data.get("controller", {})
    kind = _kind("controller", table, ("fuzzy", "pid", "none"))
    if kind == "none":
        Section("controller", table, ("type",))
    name = "controller" if has_ctl else "command"
    if not isinstance(terminal, Vehicle):
        raise ConfigError(name, data[name], 'only a vehicle has a controller '
                          '(body.type = "vehicle")')
    if kind == "none" and not has_cmd:
        return None
    if kind == "none" or not has_ctl:
        raise ConfigError("command", data["command"] if has_cmd else None,
                          'has no effect without a [controller] (type "fuzzy" or "pid")')
    if len(terminal.control_names) != 2:
        raise ConfigError("controller.type", kind,
                          "the controller sets two movable fins (main wing and tail), but "
                          f"the vehicle has {len(terminal.control_names)}")
    sec = Section("controller", table, FUZZY_KEYS if kind == "fuzzy" else PID_KEYS)
    start = sec.number("start_s", 300.0)
    limit = math.radians(sec.number("delta_limit_deg", 25.0, minimum=0.0, strict=True,
                                    maximum=90.0))
    rate = math.radians(sec.number("rate_limit_deg_s", 10.0, minimum=0.0, strict=True))
    limits = dict(delta_min=-limit, delta_max=limit, rate_limit=rate)
    if kind == "fuzzy":
        mode = sec.string("mode", "exact", choices=ctl.MODES)
        rule_table = sec.string("table", "printed", choices=ctl.TABLES)
        form = sec.string("output_form", "positional", choices=ctl.OUTPUT_FORMS)
        dKE, dKD, dKU = _gains(sec, "depth_gains", presets.PAPER_GAINS["depth"], True,
                               "K_E 1/m, K_D s/m, K_U deg/grade")
        pKE, pKD, pKU = _gains(sec, "pitch_gains", presets.PAPER_GAINS["pitch_per_deg"], True,
                               "K_E grades/deg, K_D grades/(deg/s), K_U deg/grade")
        smoothing = sec.number("smoothing", ctl.DEFAULT_SMOOTHING, minimum=0.0, strict=True)
        depth_gains, pitch_gains = ctl.gains_from_config_units((dKE, dKD, dKU),
                                                               (pKE, pKD, pKU))
        ki = sec.vector("integral_gains", [0.0, 0.0], length=2)
        for i, v in enumerate(ki):
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"{sec.field('integral_gains')}[{i}]", v, "must be a finite "
                                  "gain >= 0 (depth deg/(m s), pitch deg/(deg s))")
        if form != "positional" and any(v > 0 for v in ki):
            raise ConfigError(sec.field("integral_gains"), ki, 'must be [0, 0] with '
                              'output_form = "incremental" (it integrates already)')
        params = ctl.fuzzy_params(
            mode=mode, table=rule_table, output_form=form, depth_gains=depth_gains,
            pitch_gains=pitch_gains, smoothing=smoothing,
            integral_gains=ctl.integral_gains_from_config_units(ki), **limits)
    else:
        g = presets.PAPER_PID_GAINS
        default_depth = tuple(g[k][0] for k in ("kp_deg", "ki_deg", "kd_deg"))
        default_pitch = tuple(math.radians(g[k][1]) for k in ("kp_deg", "ki_deg", "kd_deg"))
        depth = _gains(sec, "depth", default_depth, False, "kp deg/m, ki deg/(m s), kd deg/(m/s)")
        pitch = _gains(sec, "pitch", default_pitch, False, "kp, ki, kd in deg per deg")
        params = ctl.pid_params(
            kp=(math.radians(depth[0]), pitch[0]), ki=(math.radians(depth[1]), pitch[1]),
            kd=(math.radians(depth[2]), pitch[2]), **limits)
    commands = _command(data.get("command", {}))
    return ControlLoop(params, commands, start)


def _rows(sec: Section, key: str, width: int, what: str) -> list[list[float]]:
    """A non-empty array of rows of ``width`` finite numbers."""
    f = sec.field(key)
    rows = sec.table[key]
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f, rows, f"expected a non-empty array of {what} rows")
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != width:
            raise ConfigError(f"{f}[{i}]", row, f"expected a row {what}")
        out.append([number(f"{f}[{i}][{j}]", x) for j, x in enumerate(row)])
    return out


def _current_required(sec: Section, key: str, kind: str, what: str) -> None:
    if not sec.has(key):
        raise ConfigError(sec.field(key), None, f'required when {sec.name}.type = "{kind}" '
                          f"({what})")


def _current(table: Any, t_end: float = 100.0, name: str = "current",
             allowed: tuple[str, ...] = CURRENT_TYPES) -> Any:
    """The current of ``[current]`` (``type`` among ``allowed``, default "uniform").

    ``t_end`` (s) is the default end of a Gauss-Markov realisation (the run's);
    ``name`` the section's dotted name (``current.profile`` for a nested profile).
    """
    kind = _kind(name, table, allowed)
    sec = Section(name, table, CURRENT_TYPE_KEYS[kind])
    if kind == "uniform":
        return UniformCurrent(as_array(sec.vector("velocity", [0.0, 0.0, 0.0], length=3)))
    if kind == "shear":
        return LinearShearCurrent(
            surface_velocity=jnp.asarray(sec.vector("surface_velocity", [0.0, 0.0], length=2)),
            shear=jnp.asarray(sec.vector("shear", [0.0, 0.0], length=2)),
            depth_limit=sec.number("depth_limit", math.inf, minimum=0.0, strict=True))
    if kind == "power_law":
        _current_required(sec, "seabed_depth", kind, "the water depth H, m")
        return PowerLawCurrent(
            surface_velocity=jnp.asarray(sec.vector("surface_velocity", [0.0, 0.0], length=2)),
            seabed_depth=sec.number("seabed_depth", minimum=0.0, strict=True),
            exponent=sec.number("exponent", 7.0, minimum=0.0, strict=True))
    if kind == "table":
        _current_required(sec, "depths", kind, "[z, ...] in m, increasing")
        _current_required(sec, "velocities", kind, "[[ux, uy], ...] in m/s, one per depth")
        depths = sec.vector("depths")
        if any(b <= a for a, b in zip(depths, depths[1:], strict=False)):
            raise ConfigError(sec.field("depths"), depths, "must be strictly increasing (m)")
        velocities = _rows(sec, "velocities", 2, "[ux, uy] (m/s)")
        if len(velocities) != len(depths):
            raise ConfigError(sec.field("velocities"), sec.table["velocities"],
                              f"needs one [ux, uy] row per depth ({len(depths)}), got "
                              f"{len(velocities)}")
        return TabulatedCurrent(depths=jnp.asarray(depths, dtype=float),
                                velocities=jnp.asarray(velocities, dtype=float))
    profile = None
    if sec.has("profile"):
        profile = _current(sec.table["profile"], t_end, f"{name}.profile", PROFILE_TYPES)
    if kind == "gauss_markov":
        import jax

        _current_required(sec, "mean_speed", kind, "m/s")
        speed_sigma = sec.number("speed_sigma", 0.0, minimum=0.0)
        dir_sigma = sec.number("direction_sigma_deg", 0.0, minimum=0.0)
        if speed_sigma > 0.0:
            _current_required(sec, "speed_tau_s", kind, "s, with speed_sigma > 0")
        if dir_sigma > 0.0:
            _current_required(sec, "direction_tau_s", kind, "s, with direction_sigma_deg > 0")
        limits = sec.vector("speed_limits", None, length=2)
        if limits is not None and not limits[0] < limits[1]:
            raise ConfigError(sec.field("speed_limits"), limits,
                              "must be [lower, upper] (m/s) with lower < upper")
        dt = sec.number("dt_s", 1.0, minimum=0.0, strict=True)
        end = sec.number("t_end_s", t_end, minimum=0.0, strict=True)
        end = math.ceil(end / dt - 1e-9) * dt
        return GaussMarkovCurrent.sample(
            jax.random.PRNGKey(sec.integer("seed", 0, minimum=0)), t_end=end, dt=dt,
            mean_speed=sec.number("mean_speed"), speed_sigma=speed_sigma,
            speed_tau=sec.number("speed_tau_s", 1.0, minimum=0.0, strict=True),
            mean_direction=math.radians(sec.number("mean_direction_deg", 0.0)),
            direction_sigma=math.radians(dir_sigma),
            direction_tau=sec.number("direction_tau_s", 1.0, minimum=0.0, strict=True),
            speed_limits=None if limits is None else tuple(limits), profile=profile,
            stationary_start=sec.boolean("stationary_start", True))
    # sinusoidal
    _current_required(sec, "amplitudes", kind, "[[ax, ay], ...] in m/s")
    _current_required(sec, "periods_s", kind, "[T, ...] in s, one per amplitude row")
    amplitudes = _rows(sec, "amplitudes", 2, "[ax, ay] (m/s)")
    periods = sec.vector("periods_s", minimum=0.0)
    phases = sec.vector("phases_deg", [0.0] * len(amplitudes))
    for key, values in (("periods_s", periods), ("phases_deg", phases)):
        if len(values) != len(amplitudes):
            raise ConfigError(sec.field(key), sec.table.get(key),
                              f"needs one entry per row of {name}.amplitudes "
                              f"({len(amplitudes)}), got {len(values)}")
    for i, p in enumerate(periods):
        if not p > 0.0:
            raise ConfigError(f"{sec.field('periods_s')}[{i}]", p, "must be > 0 (s)")
    base = None
    if sec.has("base"):
        base = _current(sec.table["base"], t_end, f"{name}.base",
                        tuple(k for k in CURRENT_TYPES if k != "sinusoidal"))
    return SinusoidalCurrent(amplitudes=jnp.asarray(amplitudes, dtype=float),
                             periods=jnp.asarray(periods, dtype=float),
                             phases=jnp.deg2rad(jnp.asarray(phases, dtype=float)),
                             base=base, profile=profile)


def _run_t_end(data: Mapping[str, Any]) -> float:
    """``simulation.t_end`` if it is a valid number, else the default (s): the default
    length of time grids in ``[ship]`` and ``[current]`` (checked later)."""
    sim = data.get("simulation", {})
    v = sim.get("t_end") if isinstance(sim, Mapping) else None
    if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
        return float(v)
    return float(field_default(RunConfig, "t_end"))


def _output(sec: Section) -> OutputSettings:
    times = sec.vector("snapshot_times", None, minimum=0.0)
    return OutputSettings(directory=sec.string("directory", None),
                          plots=sec.boolean("plots", True),
                          snapshot_times=None if times is None else tuple(times))


def config_from_dict(data: Mapping[str, Any], source: str | os.PathLike | None = None
                     ) -> RunConfig:
    """Build and validate a :class:`RunConfig` from a parsed TOML document.

    Args:
        data: mapping of section name -> table (as :func:`tomllib.load` returns).
        source: where ``data`` came from (recorded in the result; relative
            ``body.added_mass_file`` paths are relative to its folder).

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

    def section(name: str, keys: tuple[str, ...]) -> Section:
        return Section(name, data.get(name, {}), keys)

    base_dir = None if source is None else Path(source).parent
    body_table = data.get("body", {})
    is_vehicle = _body_type(body_table) == "vehicle"
    cable = _cable(section("cable", CABLE_KEYS), vehicle=is_vehicle)
    water = _water(section("water", WATER_KEYS))
    body = _body(body_table, base_dir)
    t_end_hint = _run_t_end(data)
    ship = _ship(section("ship", SHIP_KEYS), t_end_hint)
    current = _current(data.get("current", {}), t_end_hint)
    system = validate_system(TowSystem(cable=cable, terminal=body, ship=ship, water=water,
                                       current=current))
    preset = (Section("body", body_table, VEHICLE_KEYS).string("preset", "paper")
              if is_vehicle else None)
    inputs = _controls(section("controls", CONTROLS_KEYS), body, preset,
                       _ship_interpolation(data.get("ship", {})))
    loop = _loop(data, body)

    sim = section("simulation", SIMULATION_KEYS)
    dt = sim.number("dt", field_default(RunConfig, "dt"), minimum=0.0, strict=True)
    t_end = sim.number("t_end", field_default(RunConfig, "t_end"), minimum=0.0, strict=True)
    interval = sim.number("output_interval", field_default(RunConfig, "output_interval"),
                          minimum=0.0, strict=True)
    scheme = make_scheme(sim.string("scheme", "box"), sim.number("rho_inf", None))
    newton = NewtonOptions(
        tol=sim.number("newton_tol", field_default(NewtonOptions, "tol"), minimum=0.0, strict=True),
        max_iterations=sim.integer("max_newton_iterations",
                                   field_default(NewtonOptions, "max_iterations"), minimum=1))
    output = _output(section("output", OUTPUT_KEYS))
    return RunConfig(system=system, dt=dt, t_end=t_end, output_interval=interval,
                     scheme=scheme, newton=newton, output=output,
                     source=None if source is None else str(source), inputs=inputs,
                     loop=loop)


def load_config(path: str | os.PathLike) -> RunConfig:
    """Read a TOML run configuration (see the module docstring for its keys).

    Raises:
        ConfigError: the file is missing or unreadable, is not valid TOML, or holds
            an invalid configuration.
    """
    data = read_toml(path)
    return config_from_dict(data, source=str(path))

"""The ``towjax`` command line (console script ``towjax = towjax.cli:main``).

::

    towjax steady CONFIG.toml [--json] [--shape-csv FILE] [--png FILE]
    towjax run CONFIG.toml [--out DIR] [--t-end S] [--no-progress] [--gen-alpha RHO]
               [--netcdf] [--force]
    towjax vehicle CONFIG.toml [--json]
    towjax trim CONFIG.toml --depth D [--pitch-deg P] [--guess-deg MAIN TAIL] [--json]
    towjax controller-surface [--table printed|monotone] [--mode exact|smooth]
                              --csv FILE [--png FILE]
    towjax montecarlo CONFIG.toml --n N --out DIR [--chunk C] [--seed S]
                      [--seabed-depth M] [--t-end S] [--segments N] [--no-progress]
    towjax --version

``steady`` prints the steady tow (body depth, layback, top and bottom tension,
cable angles below the horizontal at both ends; for a vehicle also its roll,
pitch and yaw and the fin deflections, deg); with ``--json`` stdout holds
exactly one JSON object. ``run`` computes the steady state, runs the simulation
and writes ``timeseries.csv``, ``summary.json``, ``results.npz`` and PNG figures
to DIR (a vehicle's attitude and deflections are columns of the CSV and entries
of the summary). ``vehicle`` prints the derived properties of the configured
vehicle (mass, volume, CG, CB, inertia, 6x6 added-mass and rigid-body mass
matrices, per fin area, aspect ratio and lift slope). ``trim`` solves for the
main-wing and tail deflections that hold depth D (m) with pitch P (deg, default
0) in steady towing; Newton starts from the configured deflections at t = 0
(``--guess-deg`` overrides). ``controller-surface`` writes the fuzzy controller's
output z (grades) on the 19 x 19 integer grid of scaled inputs (no gains) as CSV
(header ``dE\\E,-9,...,9``, one row per dE = -9..9) and optionally a heat map.
Progress and information go to stderr, results to stdout; every command takes
``--json`` except ``run`` and ``controller-surface``, which write files.

Exit status: 0 on success, 2 for an invalid configuration or command line, 1 when
the computation fails (no convergence, slack cable, an output that cannot be
written). Errors are printed as ``towjax: error: <message>``, without a traceback.

This module only parses, calls the library and formats: the physics lives in the
library (:mod:`towjax.config`, :func:`towjax.steady_state`, :func:`towjax.simulate`,
:mod:`towjax.postprocess`, :mod:`towjax.plotting`).
"""

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import towjax
from towjax.config import MAX_SEGMENTS, RunConfig, load_config, make_scheme
from towjax.errors import ConfigError, RunInterrupted, TowjaxError
from towjax.files import jsonable, write_csv, write_json
from towjax.postprocess import DOF_NAMES, steady_shape, steady_summary, vehicle_properties
from towjax.results import OK, STATUS_TEXT
from towjax.schedules import as_schedule
from towjax.vehicle import Vehicle

__all__ = ["build_parser", "main"]

PROG = "towjax"


def _info(message: str) -> None:
    """A progress/information line on stderr (stdout is for results)."""
    sys.stderr.write(f"{PROG}: {message}\n")
    sys.stderr.flush()


def _table(rows: Sequence[tuple[str, str, str]], title: str | None = None) -> str:
    """Rows of (label, value, unit), aligned."""
    wl = max(len(r[0]) for r in rows)
    wv = max(len(r[1]) for r in rows)
    lines = [title] if title else []
    lines += [f"  {label:<{wl}}  {value:>{wv}}  {unit}".rstrip() for label, value, unit in rows]
    return "\n".join(lines)


def _fixed(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, without a "-0.000" for round-off."""
    return f"{round(float(value), digits) + 0.0:.{digits}f}"


def _vehicle_rows(s: dict[str, Any], prefix: str = "") -> list[tuple[str, str, str]]:
    """Rows of a vehicle's named outputs (roll_deg, ..., delta_..._deg) in ``s``."""
    rows = []
    for key in ("roll_deg", "pitch_deg", "yaw_deg"):
        if prefix + key in s:
            rows.append((key[:-4], _fixed(s[prefix + key], 4), "deg"))
    for key in s:
        if key.startswith(prefix + "delta_") and key.endswith("_deg"):
            label = key[len(prefix) + len("delta_"):-len("_deg")]
            rows.append((f"deflection {label}", _fixed(s[key], 4), "deg"))
    return rows


def _steady_rows(s: dict[str, Any]) -> list[tuple[str, str, str]]:
    return [
        ("ship speed", f"{s['ship_speed_m_s']:.3f}", "m/s"),
        ("body depth", f"{s['depth_m']:.2f}", "m"),
        ("layback", f"{s['layback_m']:.2f}", "m"),
        ("top tension (ship)", f"{s['top_tension_N']:.1f}", "N"),
        ("bottom tension (body)", f"{s['bottom_tension_N']:.1f}", "N"),
        ("top angle", f"{s['top_angle_deg']:.2f}", "deg below horizontal"),
        ("bottom angle", f"{s['bottom_angle_deg']:.2f}", "deg below horizontal"),
        *_vehicle_rows(s),
        ("segments", f"{s['n_segments']:d}", ""),
    ]


def _steady(cfg: RunConfig):
    """The steady state of ``cfg`` and its summary; logs the wall time to stderr."""
    n = cfg.system.cable.n_segments
    _info(f"steady state ({n} segments) ...")
    t0 = time.perf_counter()
    steady = towjax.steady_state(cfg.system, scheme=cfg.scheme, inputs=cfg.inputs)
    wall = time.perf_counter() - t0
    _info(f"steady state done in {wall:.1f} s "
          f"({int(steady.newton_iterations)} Newton iterations)")
    return steady, steady_summary(steady, cfg.system, cfg.inputs), wall


def cmd_steady(args: argparse.Namespace) -> int:
    """``towjax steady``: print the steady tow of a configuration."""
    cfg = load_config(args.config)
    steady, summary, _ = _steady(cfg)
    if args.shape_csv:
        write_csv(Path(args.shape_csv), steady_shape(steady, cfg.system))
        _info(f"wrote {args.shape_csv}")
    if args.png:
        from towjax.plotting import plot_steady_shape, save_figure

        save_figure(plot_steady_shape(steady, cfg.system), args.png, close=True)
        _info(f"wrote {args.png}")
    if args.json:
        print(json.dumps(jsonable(summary)))
    else:
        print(_table(_steady_rows(summary), title=f"Steady tow: {args.config}"))
    return 0


#: The files ``towjax run`` writes into its output directory.
RUN_FILES = ("timeseries.csv", "summary.json", "results.npz", "results.nc",
             "time_histories.png", "cable_snapshots.png")


def cmd_run(args: argparse.Namespace) -> int:
    """``towjax run``: steady state, simulation, output files."""
    _check_netcdf(args)
    cfg = load_config(args.config)
    if args.t_end is not None:
        cfg = dataclasses.replace(cfg, t_end=args.t_end)
    if args.gen_alpha is not None:
        cfg = dataclasses.replace(cfg, scheme=make_scheme(
            "generalized_alpha", args.gen_alpha, field="--gen-alpha", rho_field="--gen-alpha"))
    out = args.out if args.out is not None else cfg.output.directory
    if out is None:
        raise ConfigError("--out", None, "give --out DIR (or output.directory in the config)")
    if args.out is None:
        out = _output_dir(out, "output.directory")
        # A directory named in a config file may be anywhere: results there are only
        # replaced when asked (an explicit --out is the request itself).
        old = [name for name in RUN_FILES if (out / name).exists()]
        if old and not args.force:
            raise ConfigError("output.directory", str(out), f"holds the results of an "
                              f"earlier run ({', '.join(old)}): give --force to replace "
                              "them, or --out DIR")
    else:
        out = _output_dir(out)

    steady, steady_summary, steady_s = _steady(cfg)
    n_steps = int(round(cfg.t_end / cfg.dt))
    _info(f"simulating {cfg.t_end:g} s in {n_steps} steps of {cfg.dt:g} s "
          f"({cfg.scheme.name} scheme); compiling ...")
    interrupt = None
    try:
        res = towjax.simulate(cfg.system, steady, dt=cfg.dt, t_end=cfg.t_end,
                              output_interval=cfg.output_interval, scheme=cfg.scheme,
                              options=cfg.newton, inputs=cfg.inputs, raise_on_failure=False,
                              progress=not args.no_progress, loop=cfg.loop)
    except RunInterrupted as exc:  # Ctrl-C: keep what was computed
        if exc.results is None:
            raise
        interrupt, res = exc, exc.results
    _info(f"compile {res.compile_s:.1f} s, run {res.run_s:.1f} s "
          f"({1e6 * res.run_s / max(len(res.step_t), 1):.0f} us per step)")
    if res.status != OK:  # the files hold what was computed, up to the failure
        res = res.until_failure()
        what = ("interrupted" if interrupt is not None else
                f"step failed at t = {res.failure['time']:g} s ({STATUS_TEXT[res.status]})")
        _info(f"{what}: writing the {len(res.t)} outputs up to t = {res.t[-1]:g} s")

    columns = res.timeseries()
    metrics: dict[str, Any] = {}
    if cfg.loop is not None:
        from towjax import paper

        cmd = paper.commanded_depth(cfg.loop, res.t)
        names = list(columns)
        i = names.index("depth_m") + 1
        columns = {k: columns[k] for k in names[:i]} | {"depth_cmd_m": cmd} | {
            k: columns[k] for k in names[i:]}
        from_s = paper.metrics_window_start(cfg.loop, float(res.t[-1]))
        if from_s is None:
            _info(f"the run ends before the controller's switch-on at "
                  f"{float(cfg.loop.start_time):g} s: no control metrics")
        elif res.status == OK:
            metrics = {"metrics_from_s": from_s,
                       **paper.paper_metrics(res, cmd, limit_deg=paper.loop_limit_deg(cfg.loop),
                                             from_s=from_s)}
    write_csv(out / "timeseries.csv", columns)
    res.save(out / "results.npz")
    if args.netcdf:
        _write_netcdf(res, out, args.config, {"command": "towjax run",
                                              "requested_t_end_s": float(cfg.t_end),
                                              "steady": steady_summary, **metrics})
    summary = {
        **res.summary(),
        "requested_t_end_s": float(cfg.t_end),
        "failure": res.failure,
        "steady": steady_summary,
        "steady_s": steady_s,
        "compile_s": res.compile_s,
        "run_s": res.run_s,
        "config": str(args.config),
        "settings": cfg.settings(),
        "towjax_version": towjax.__version__,
        **metrics,
    }
    write_json(out / "summary.json", summary)
    if cfg.output.plots:
        from towjax.plotting import plot_cable_snapshots, plot_time_histories, save_figure

        save_figure(plot_time_histories(res), out / "time_histories.png", close=True)
        save_figure(plot_cable_snapshots(res, times=cfg.output.snapshot_times),
                    out / "cable_snapshots.png", close=True)
    _info(f"wrote {out.resolve()}/ ({', '.join(n for n in RUN_FILES if (out / n).exists())})")

    s = res.summary()
    rows = [
        ("duration", f"{s['t_end_s']:g}", "s"),
        ("steps", f"{s['n_steps']:d}", f"(dt = {cfg.dt:g} s, {cfg.scheme.name})"),
        ("segments", f"{s['n_segments']:d}", ""),
        ("steady depth", f"{steady_summary['depth_m']:.2f}", "m"),
        ("final depth", f"{s['final_depth_m']:.2f}", "m"),
        ("final layback", f"{s['final_layback_m']:.2f}", "m"),
        ("max top tension", f"{s['max_top_tension_N']:.1f}", "N"),
        ("min bottom tension", f"{s['min_bottom_tension_N']:.1f}", "N"),
        *[(f"final {label}", value, unit) for label, value, unit in _vehicle_rows(s, "final_")],
        *([("max |pitch|", _fixed(s["max_abs_pitch_deg"], 4), "deg")]
          if "max_abs_pitch_deg" in s else []),
        ("Newton iterations", f"{s['newton_mean_iterations']:.2f}",
         f"mean per step (max {s['newton_max_iterations']})"),
        *([("depth RMS error", f"{metrics['depth_rms_error_m']:.4f}",
            f"m (t >= {metrics['metrics_from_s']:g} s)"),
           ("depth max error", f"{metrics['depth_max_error_m']:.4f}", "m")]
          if metrics else []),
        ("compile / run", f"{res.compile_s:.1f} / {res.run_s:.1f}", "s"),
        ("status", "ok" if res.status == OK else
         f"{'INTERRUPTED' if interrupt is not None else 'FAILED'} ({res.status})",
         STATUS_TEXT[res.status] if res.status != OK else ""),
    ]
    print(_table(rows, title=f"Run: {args.config} -> {out}/"))
    if interrupt is not None:
        raise interrupt
    res.raise_for_status()
    return 0


def _vehicle_of(cfg: RunConfig, command: str) -> Vehicle:
    """The configured vehicle, or a ConfigError for another body type."""
    terminal = cfg.system.terminal
    if not isinstance(terminal, Vehicle):
        kind = type(terminal).__name__
        raise ConfigError("body.type", kind, f'"towjax {command}" needs a towed vehicle: '
                          'set body.type = "vehicle"')
    return terminal


def _matrix_text(m: Any, labels: Sequence[str] | None = None, fmt: str = "{:>11.4g}") -> str:
    """A matrix as aligned text, optionally with row labels."""
    m = np.asarray(m, dtype=float)
    w = max((len(x) for x in labels), default=0) if labels else 0
    lines = []
    for i, row in enumerate(m):
        label = f"{labels[i]:<{w}}  " if labels else ""
        lines.append("    " + label + " ".join(fmt.format(x) for x in row))
    return "\n".join(lines)


def _vehicle_text(props: dict[str, Any], title: str) -> str:
    """The table of ``towjax vehicle``."""

    def vec(v: Sequence[float]) -> str:
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    rows = [
        ("mass", f"{props['mass_kg']:.2f}", "kg"),
        ("displaced volume", f"{props['displaced_volume_m3']:.5f}", "m^3"),
        ("weight", f"{props['weight_N']:.1f}", "N"),
        ("buoyancy", f"{props['buoyancy_N']:.1f}", "N"),
        ("wet weight", f"{props['wet_weight_N']:.1f}", "N"),
        ("hull length x diameter",
         f"{props['hull_length_m']:.3g} x {props['hull_diameter_m']:.3g}", "m"),
        ("centre of gravity", vec(props["cg_m"]), "m (body axes: x fwd, z down)"),
        ("centre of buoyancy", vec(props["cb_m"]), "m"),
        ("tow point", vec(props["tow_point_m"]), "m"),
    ]
    dof = list(DOF_NAMES)
    parts = [
        _table(rows, title=title),
        "  inertia tensor about the CG (kg m^2):",
        _matrix_text(props["inertia_kg_m2"], ["x", "y", "z"]),
        f"  added mass M_A ({props['added_mass_source']}; kg, kg m, kg m^2; "
        f"{', '.join(dof)}):",
        _matrix_text(props["added_mass"], dof),
        "  rigid-body mass M_RB (about the body origin):",
        _matrix_text(props["rigid_body_mass"], dof),
        "  fins:",
    ]
    fin_rows = [("name", "orient.", "movable", "chord m", "span m", "area m^2", "AR",
                 "CL_a /rad")]
    for f in props["fins"]:
        fin_rows.append((f["name"], f["orientation"], "yes" if f["movable"] else "no",
                         f"{f['chord_m']:.3g}", f"{f['span_m']:.3g}", f"{f['area_m2']:.4g}",
                         f"{f['aspect_ratio']:.4g}", f"{f['lift_slope_per_rad']:.4g}"))
    widths = [max(len(r[i]) for r in fin_rows) for i in range(len(fin_rows[0]))]
    parts += ["    " + "  ".join(c.ljust(w) if i < 3 else c.rjust(w)
                                  for i, (c, w) in enumerate(zip(r, widths, strict=True)))
              for r in fin_rows]
    names = props["control_names"]
    parts.append("  controls (in input order): " + (", ".join(names) if names else "none"))
    return "\n".join(parts)


def cmd_vehicle(args: argparse.Namespace) -> int:
    """``towjax vehicle``: derived properties of the configured vehicle."""
    cfg = load_config(args.config)
    props = vehicle_properties(_vehicle_of(cfg, "vehicle"), cfg.system.water)
    if args.json:
        print(json.dumps(jsonable(props)))
    else:
        print(_vehicle_text(props, title=f"Vehicle: {args.config}"))
    return 0


#: Output directories this command created (see :func:`main`).
_CREATED: list[Path] = []


def _output_dir(path: str | Path, option: str = "--out") -> Path:
    """The output directory ``path``, created now, before any computation (a path that
    is a file, or cannot be created or written, is a command-line error: exit 2)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(path), "exists and is not a directory")
    if not out.exists():
        _CREATED.append(out)  # removed again if the command ends with nothing in it
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(option, str(path), f"cannot be created: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(option, str(path), "is not writable")
    return out


def _check_netcdf(args: argparse.Namespace) -> None:
    """``--netcdf`` needs the optional extra: refused before any computation without it."""
    from towjax import netcdf

    if args.netcdf and not netcdf.available():
        raise ConfigError("--netcdf", True, f"needs xarray: {netcdf.INSTALL_HINT}")


def _write_netcdf(res, out: Path, config: str | None, attrs: dict) -> None:
    """``out/results.nc`` with the configuration's text as an attribute."""
    from towjax import netcdf

    text = None if config is None else Path(config).read_bytes().decode("utf-8-sig")
    netcdf.write(res, out / "results.nc", config=text, attrs=attrs)


def _finite(name: str, value: float, positive: bool = False) -> float:
    if not math.isfinite(value) or (positive and not value > 0.0):
        raise ConfigError(name, value, "must be a finite number" + (" > 0" if positive else ""))
    return float(value)


def cmd_trim(args: argparse.Namespace) -> int:
    """``towjax trim``: the deflections that hold a depth and pitch in steady towing."""
    from towjax.trim import trim

    cfg = load_config(args.config)
    vehicle = _vehicle_of(cfg, "trim")
    names = vehicle.control_names
    if len(names) != 2:
        raise ConfigError("body.fin", list(names), "trim needs exactly two movable fins (main "
                          f"wing and tail); the vehicle has {len(names)}")
    depth = _finite("--depth", args.depth, positive=True)
    pitch_deg = _finite("--pitch-deg", args.pitch_deg)
    if args.guess_deg is not None:
        guess = np.radians([_finite("--guess-deg", g) for g in args.guess_deg])
    elif cfg.inputs is not None:
        guess = np.asarray(as_schedule(cfg.inputs).at(0.0), dtype=float)
    else:
        guess = None
    n = cfg.system.cable.n_segments
    _info(f"trim for depth {depth:g} m, pitch {pitch_deg:g} deg ({n} segments) ...")
    t0 = time.perf_counter()
    deflections, outputs = trim(cfg.system, depth, math.radians(pitch_deg),
                                guess=None if guess is None else np.asarray(guess))
    wall = time.perf_counter() - t0
    _info(f"trim done in {wall:.1f} s")
    deg = np.degrees(np.asarray(deflections, dtype=float))
    named = {k: float(v) for k, v in vehicle.describe(np.zeros(vehicle.n_unknowns),
                                                      np.asarray(deflections)).items()
             if k.startswith("delta_")}
    out = np.asarray(outputs, dtype=float)
    result = {
        "target_depth_m": depth, "target_pitch_deg": pitch_deg,
        **named,
        "deflections_deg": [float(x) for x in deg],
        "control_names": list(names),
        "depth_m": float(out[0]), "pitch_deg": math.degrees(out[1]),
        "roll_deg": math.degrees(out[2]),
        "n_segments": int(n), "wall_s": wall,
    }
    if args.json:
        print(json.dumps(jsonable(result)))
    else:
        rows = [("target depth", f"{depth:.2f}", "m"),
                ("target pitch", f"{pitch_deg:.3f}", "deg"),
                *[(f"deflection {k[len('delta_'):-len('_deg')]}", _fixed(v, 4), "deg")
                  for k, v in named.items()],
                ("achieved depth", _fixed(result["depth_m"], 4), "m"),
                ("achieved pitch", _fixed(result["pitch_deg"], 5), "deg"),
                ("achieved roll", _fixed(result["roll_deg"], 5), "deg"),
                ("segments", f"{n:d}", "")]
        print(_table(rows, title=f"Trim: {args.config}"))
    return 0


def cmd_controller_surface(args: argparse.Namespace) -> int:
    from towjax.controller import surface
    from towjax.files import control_surface_csv
    from towjax.plotting import plot_control_surface

    if args.mode == "smooth" and not args.smoothing > 0:
        raise ConfigError("--smoothing", args.smoothing, "a temperature > 0, grades")
    z = surface(args.table, args.mode, args.smoothing)
    path = Path(args.csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(control_surface_csv(z))
    if args.png:
        from towjax.plotting import save_figure

        fig = plot_control_surface(
            z, title=f"Fuzzy control surface ({args.table} table, {args.mode})")
        save_figure(fig, args.png, close=True)
    _info(f"control surface z in [{z.min():.4f}, {z.max():.4f}] grades -> {path}")
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    """``towjax paper --out DIR [--config FILE]``: the paper's scenario, Figs. 5-8, metrics."""
    from towjax import paper

    _check_netcdf(args)
    if args.config is not None:
        for flag, value in (("--segments", args.segments), ("--mode", args.mode),
                            ("--table", args.table), ("--controller", args.controller)):
            if value is not None:
                raise ConfigError(flag, value, "cannot be combined with --config (set it in "
                                  "the configuration: cable.n_segments, [controller])")
        cfg = load_config(args.config)
        if args.t_end is not None:
            cfg = dataclasses.replace(cfg, t_end=args.t_end)
        if cfg.loop is None:
            raise ConfigError("controller", None, f"{args.config} has no [controller] section "
                              '(type "fuzzy" or "pid"): towjax paper needs a closed loop')
        from_s = paper.metrics_window_start(cfg.loop, cfg.t_end)
        if from_s is None:
            raise ConfigError("simulation.t_end", cfg.t_end, "must reach the controller's "
                              f"switch-on at controller.start_s = {cfg.loop.start_time:g} s")
        out = _output_dir(args.out)
        _info(f"paper scenario from {args.config}: N = {cfg.system.cable.n_segments}, "
              f"t_end = {cfg.t_end:g} s, {cfg.settings()['controller']['type']} controller")
        res, cmd = paper.run_config(cfg, progress=not args.no_progress)
        pitch_cmd = np.degrees(paper.commands_at(cfg.loop, res.t)[:, 1])
        summary = paper.write_outputs(res, cmd, out,
                                      start_s=float(cfg.loop.start_time),
                                      limit_deg=paper.loop_limit_deg(cfg.loop), from_s=from_s,
                                      pitch_cmd_deg=pitch_cmd)
    else:
        segments = 100 if args.segments is None else args.segments
        if not 2 <= segments <= MAX_SEGMENTS:
            raise ConfigError("--segments", segments,
                              f"must be an integer from 2 to {MAX_SEGMENTS}")
        t_end = 1500.0 if args.t_end is None else _finite("--t-end", args.t_end, True)
        if t_end <= 400.0 or abs(t_end - round(t_end)) > 1e-9 * t_end:
            raise ConfigError("--t-end", t_end, "must be a whole number of seconds > 400 (the "
                              "outputs are 1 s apart; the paper's metrics are taken from "
                              "t = 400 s, 100 s after the controller switches on)")
        out = _output_dir(args.out)
        mode = args.mode or "exact"
        table = args.table or "printed"
        controller = args.controller or "fuzzy"
        from_s = 400.0
        what = ("PID controller" if controller == "pid" else
                f"{mode} fuzzy controller, {table} rule table")
        _info(f"paper scenario: N = {segments}, t_end = {t_end:g} s, {what}")
        res, cmd = paper.run_paper(n_segments=segments, t_end=t_end, mode=mode, table=table,
                             controller=controller, progress=not args.no_progress)
        summary = paper.write_outputs(res, cmd, out)
    if args.netcdf:
        _write_netcdf(res, out, args.config, {"command": "towjax paper", **summary})
    rows = [(k, f"{v:.4g}" if isinstance(v, float) else str(v), "") for k, v in summary.items()]
    print(_table(rows, title=f"Paper scenario metrics (t >= {from_s:g} s) -> {args.out}"))
    return 0


def _uniform_param(text: str):
    """``PATH=LO,HI`` of ``--param`` -> (path, Uniform(LO, HI))."""
    from towjax.montecarlo import Uniform

    path, sep, rng = text.partition("=")
    parts = rng.split(",")
    try:
        lo, hi = (float(x) for x in parts) if sep and len(parts) == 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ConfigError("--param", text, "must be PATH=LO,HI with finite LO <= HI, e.g. "
                          "system.terminal.mass=520,540")
    return path.strip(), Uniform(lo, hi)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """``towjax montecarlo CONFIG --n N --out DIR``: scenarios with random currents."""
    from towjax import montecarlo as mc
    from towjax.config import config_from_dict, read_toml
    from towjax.paper import loop_limit_deg, metrics_window_start

    for name, value, low in (("--n", args.n, 1), ("--chunk", args.chunk, 1),
                             ("--segments", args.segments, 2)):
        if value is not None and value < low:
            raise ConfigError(name, value, f"must be an integer >= {low}")
    if args.segments is not None and args.segments > MAX_SEGMENTS:
        raise ConfigError("--segments", args.segments, f"must be an integer <= {MAX_SEGMENTS}")
    if args.ship_speed is not None and args.ship_speed[0] > args.ship_speed[1]:
        raise ConfigError("--ship-speed", " ".join(f"{v:g}" for v in args.ship_speed),
                          "must be LO HI with LO <= HI")
    data = read_toml(args.config)
    if args.segments is not None:
        data.setdefault("cable", {})["n_segments"] = int(args.segments)
    if args.t_end is not None:
        data.setdefault("simulation", {})["t_end"] = _finite("--t-end", args.t_end, True)
    cfg = config_from_dict(data, source=args.config)
    seabed = (None if args.seabed_depth is None
              else _finite("--seabed-depth", args.seabed_depth, positive=True))
    params = dict(_uniform_param(t) for t in args.param or ())
    if args.ship_speed is not None:
        lo, hi = (_finite("--ship-speed", v, positive=True) for v in args.ship_speed)
        params["system.ship.speeds"] = mc.Uniform(lo, hi)
    dist, passes, what = mc.distribution_for_config(
        cfg, max_current_speed=args.max_current_speed, parameters=params)
    limit = None
    if cfg.loop is not None:
        t_from = metrics_window_start(cfg.loop, cfg.t_end)
        if t_from is None:
            raise ConfigError("simulation.t_end", cfg.t_end, "must reach the controller's "
                              f"switch-on at controller.start_s = {cfg.loop.start_time:g} s")
        if hasattr(cfg.loop.params, "delta_max"):
            limit = math.radians(loop_limit_deg(cfg.loop))
    else:
        t_from = 0.0
        _info("no [controller]: open-loop runs (the depth command is the body's own depth)")
    interval = cfg.output_interval or cfg.dt
    _info(f"Monte Carlo of {args.n} scenarios from {args.config}: "
          f"N = {cfg.system.cable.n_segments}, t_end = {cfg.t_end:g} s, metrics from "
          f"{t_from:g} s; {what}" + (f"; {', '.join(params)}" if params else ""))
    out = _output_dir(args.out)
    res = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=args.n, key=args.seed,
                        distribution=dist, dt=cfg.dt, t_end=cfg.t_end, output_interval=interval,
                        t_from=t_from, scheme=cfg.scheme, options=cfg.newton,
                        seabed_depth=seabed, limit=limit, chunk=args.chunk, series=True,
                        steady_passes=passes, progress=not args.no_progress)
    info = res.info
    _info(f"{args.n} scenarios in {info['wall_s']:.1f} s (compile {info['compile_s']:.1f} s, "
          f"{info['n_devices']} device(s), chunk {info['chunk']}; "
          f"{info['scenario_steps_per_s']:.0f} scenario-steps/s)")
    summary = mc.summarize(res)
    write_csv(out / "metrics.csv", mc.to_columns(res))
    report = {"config": str(args.config), "n": args.n, "seed": args.seed,
              "distribution": what, "varied_parameters": sorted(res.parameters),
              "settings": {**cfg.settings(), "n_segments": cfg.system.cable.n_segments,
                           "metrics_from_s": t_from, "seabed_depth_m": seabed,
                           "steady_passes": passes},
              **summary, "run": info}
    write_json(out / "summary.json", report)
    written = ["metrics.csv", "summary.json"]
    if cfg.output.plots:
        from towjax.plotting import plot_fan_chart, plot_metric_histograms, save_figure

        ok = ~res.failed
        fig = plot_fan_chart(res.t, res.series["depth"][ok], res.series["depth_command"][ok],
                             title=f"Depth of {int(ok.sum())} scenarios ({res.n - int(ok.sum())}"
                             " failed)")
        save_figure(fig, out / "fan_chart.png", close=True)
        fig = plot_metric_histograms(res.metrics, title=f"{int(ok.sum())} scenarios")
        save_figure(fig, out / "histograms.png", close=True)
        written += ["fan_chart.png", "histograms.png"]
    print(mc.summary_table(summary, title=f"Monte Carlo, {args.n} scenarios "
                           f"(t >= {t_from:g} s) -> {out}/{{{','.join(written)}}}"))
    return 0 if summary["n_ok"] > 0 else 1


def cmd_cache(args: argparse.Namespace) -> int:
    """``towjax cache [--clear]``."""
    from towjax import _cache

    where = towjax.compilation_cache_dir
    if where is None:
        print("compilation cache: off (TOWJAX_CACHE_DIR=off)")
        return 0
    if args.clear:
        print(f"removed {_cache.clear(where)} files from {where}")
        return 0
    n, size = _cache.cache_size(where)
    print(f"compilation cache: {where}\n  {n} entries, {size / 2**20:.1f} MiB")
    return 0


def controller_surface_main(argv: Sequence[str] | None = None) -> int:
    """``towjax controller-surface`` with ``argv`` (options only); the exit status."""
    return main(["controller-surface", *(sys.argv[1:] if argv is None else argv)])


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``towjax`` command."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="towjax: towed-cable simulator (steady tow and time runs).")
    parser.add_argument("--version", action="version", version=f"{PROG} {towjax.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("steady", help="compute and print the steady tow of a configuration",
                       description="Compute the steady tow of CONFIG.toml and print body "
                       "depth, layback, tensions and cable angles.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (and nothing else) on stdout")
    p.add_argument("--shape-csv", metavar="FILE",
                   help="write the node-by-node steady shape as CSV")
    p.add_argument("--png", metavar="FILE", help="save a figure of the steady shape")
    p.set_defaults(func=cmd_steady)

    p = sub.add_parser("run", help="steady state, then a time-domain run with output files",
                       description="Compute the steady state of CONFIG.toml, simulate, and "
                       "write timeseries.csv, summary.json, results.npz and PNG figures.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (default: output.directory of the config)")
    p.add_argument("--t-end", type=float, metavar="S",
                   help="duration in s (overrides simulation.t_end)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--gen-alpha", type=float, metavar="RHO",
                   help="use the generalized-alpha scheme with rho_inf = RHO in [0, 1]")
    p.add_argument("--netcdf", action="store_true",
                   help="also write results.nc (NetCDF; needs towjax[netcdf])")
    p.add_argument("--force", action="store_true",
                   help="replace the results of an earlier run in output.directory of the "
                   "config (results in an explicit --out DIR are always replaced)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("vehicle", help="derived properties of the configured vehicle",
                       description="Print the mass, displaced volume, CG, CB, inertia, "
                       "added-mass and rigid-body mass matrices and the fins' area, aspect "
                       "ratio and lift slope of the vehicle of CONFIG.toml.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (and nothing else) on stdout")
    p.set_defaults(func=cmd_vehicle)

    p = sub.add_parser("trim", help="fin deflections that hold a depth and pitch",
                       description="Solve for the main-wing and tail deflections that hold "
                       "the vehicle of CONFIG.toml at depth D with pitch P in steady towing.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--depth", type=float, required=True, metavar="D",
                   help="target depth of the vehicle, m (positive down)")
    p.add_argument("--pitch-deg", type=float, default=0.0, metavar="P",
                   help="target pitch, deg, nose up positive (default 0)")
    p.add_argument("--guess-deg", type=float, nargs=2, metavar=("MAIN", "TAIL"),
                   help="initial deflections, deg (default: the configured ones at t = 0)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (and nothing else) on stdout")
    p.set_defaults(func=cmd_trim)

    p = sub.add_parser("controller-surface", help="the fuzzy controller's output on the grade grid",
                       description="Write the paper-exact fuzzy controller's output z (grades) "
                       "on the 19x19 integer grid of scaled inputs (no gains) as CSV: header "
                       "row dE\\E,-9,...,9, one row per dE = -9..9.")
    p.add_argument("--table", choices=("printed", "monotone"), default="printed",
                   help="rule table: the paper's Table 2 as printed (default), or monotone")
    p.add_argument("--mode", choices=("exact", "smooth"), default="exact",
                   help="exact (the paper's controller, default) or smooth")
    p.add_argument("--smoothing", type=float, default=0.05, metavar="TAU",
                   help="temperature of the smooth mode, grades (default 0.05)")
    p.add_argument("--csv", metavar="FILE", required=True, help="output CSV file")
    p.add_argument("--png", metavar="FILE", help="also save a heat map of the surface")
    p.set_defaults(func=cmd_controller_surface)

    p = sub.add_parser("paper", help="reproduce the paper's Figs. 5-8 (closed-loop run)",
                       description="Steady tow at 7/0.4 deg, fuzzy control from t = 300 s "
                       "along h_d = 253.6 + 10 sin(2 pi t/600): writes fig5..fig8, "
                       "paper_figures.png, timeseries.csv and summary.json to DIR.")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--config", metavar="FILE",
                   help="build the scenario (system, time stepping, [controller], [command]) "
                   "from this configuration instead of the presets, e.g. examples/paper.toml")
    p.add_argument("--segments", type=int, help="cable segments (default 100; not with --config)")
    p.add_argument("--t-end", type=float,
                   help="duration, s (default 1500, or simulation.t_end of --config)")
    p.add_argument("--mode", choices=("exact", "smooth"), help="default exact")
    p.add_argument("--table", choices=("printed", "monotone"), help="default printed")
    p.add_argument("--controller", choices=("fuzzy", "pid"),
                   help="the paper's fuzzy controller (default) or the PID baseline")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--netcdf", action="store_true",
                   help="also write results.nc (NetCDF; needs towjax[netcdf])")
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser("montecarlo", help="many closed-loop runs with random currents",
                       description="Run N scenarios of CONFIG.toml with random currents "
                       "(and any --param), batched and chunked over all devices; write "
                       "metrics.csv (one row per scenario), summary.json, fan_chart.png and "
                       "histograms.png to DIR. Without a [current] section the default "
                       "distribution of docs/monte-carlo.md is sampled.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--n", type=int, default=256, help="number of scenarios (default 256)")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--chunk", type=int, default=32,
                   help="scenarios per compiled batch (default 32): bounds the memory")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--seabed-depth", type=float, metavar="M",
                   help="water depth, m: report the minimum clearance under the vehicle")
    p.add_argument("--t-end", type=float, metavar="S", help="override simulation.t_end, s")
    p.add_argument("--segments", type=int, metavar="N", help="override cable.n_segments")
    p.add_argument("--max-current-speed", type=float, default=0.5, metavar="V",
                   help="upper bound of the random mean current speed, m/s (default 0.5)")
    p.add_argument("--ship-speed", type=float, nargs=2, metavar=("LO", "HI"),
                   help="also draw the ship speed uniformly on [LO, HI], m/s")
    p.add_argument("--param", action="append", metavar="PATH=LO,HI",
                   help="also draw this leaf of the system or loop uniformly, e.g. "
                   "system.terminal.mass=520,540 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=cmd_montecarlo)

    p = sub.add_parser("cache", help="where compiled programs are kept; clear them",
                       description="Print the persistent compilation cache's directory, "
                       "its entries and size (TOWJAX_CACHE_DIR chooses it, "
                       "TOWJAX_CACHE_DIR=off disables it); --clear deletes the entries.")
    p.add_argument("--clear", action="store_true", help="delete the cached programs")
    p.set_defaults(func=cmd_cache)

    from tuning.cli_tune import add_parser as add_tune_parser  # the design studies

    add_tune_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``towjax`` command; returns the exit status.

    Args:
        argv: arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return _run_command(args)
    except (ConfigError, FileNotFoundError) as exc:
        _error(exc)
        return 2
    except (TowjaxError, OSError) as exc:
        _error(exc)
        return 1
    except KeyboardInterrupt as exc:
        sys.stderr.write(f"\n{PROG}: interrupted" + (f" ({exc})" if str(exc) else "") + "\n")
        return 130


def _run_command(args: argparse.Namespace) -> int:
    """The command; a command that stops before it wrote anything (an error, Ctrl-C)
    leaves no empty output directory of its own behind."""
    _CREATED.clear()
    try:
        return args.func(args)
    except BaseException:
        for out in reversed(_CREATED):
            if out.is_dir() and not any(out.iterdir()):
                out.rmdir()
        raise
    finally:
        _CREATED.clear()


def _error(exc: BaseException) -> None:
    if isinstance(exc, OSError) and exc.filename is not None:
        message = f"{exc.strerror or exc}: {exc.filename}"
    else:
        message = str(exc)
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()


if __name__ == "__main__":
    sys.exit(main())

"""``towjax vehicle``, ``towjax trim`` and ``towjax controller-surface``: the configured
vehicle's derived properties, its trim, and the fuzzy controller's surface."""

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from towjax.cli.common import (
    finite,
    fixed,
    info,
    table,
)
from towjax.config import RunConfig, load_config
from towjax.controller import surface
from towjax.errors import ConfigError
from towjax.files import control_surface_csv, jsonable
from towjax.plotting import plot_control_surface, save_figure
from towjax.postprocess import DOF_NAMES, vehicle_properties
from towjax.schedules import as_schedule
from towjax.trim import trim
from towjax.vehicle import Vehicle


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
        table(rows, title=title),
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


def cmd_trim(args: argparse.Namespace) -> int:
    """``towjax trim``: the deflections that hold a depth and pitch in steady towing."""
    cfg = load_config(args.config)
    vehicle = _vehicle_of(cfg, "trim")
    names = vehicle.control_names
    if len(names) != 2:
        raise ConfigError("body.fin", list(names), "trim needs exactly two movable fins (main "
                          f"wing and tail); the vehicle has {len(names)}")
    depth = finite("--depth", args.depth, positive=True)
    pitch_deg = finite("--pitch-deg", args.pitch_deg)
    if args.guess_deg is not None:
        guess = np.radians([finite("--guess-deg", g) for g in args.guess_deg])
    elif cfg.inputs is not None:
        guess = np.asarray(as_schedule(cfg.inputs).at(0.0), dtype=float)
    else:
        guess = None
    n = cfg.system.cable.n_segments
    info(f"trim for depth {depth:g} m, pitch {pitch_deg:g} deg ({n} segments) ...")
    t0 = time.perf_counter()
    deflections, outputs = trim(cfg.system, depth, math.radians(pitch_deg),
                                guess=None if guess is None else np.asarray(guess))
    wall = time.perf_counter() - t0
    info(f"trim done in {wall:.1f} s")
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
                *[(f"deflection {k[len('delta_'):-len('_deg')]}", fixed(v, 4), "deg")
                  for k, v in named.items()],
                ("achieved depth", fixed(result["depth_m"], 4), "m"),
                ("achieved pitch", fixed(result["pitch_deg"], 5), "deg"),
                ("achieved roll", fixed(result["roll_deg"], 5), "deg"),
                ("segments", f"{n:d}", "")]
        print(table(rows, title=f"Trim: {args.config}"))
    return 0


def cmd_controller_surface(args: argparse.Namespace) -> int:
    if args.mode == "smooth" and not args.smoothing > 0:
        raise ConfigError("--smoothing", args.smoothing, "a temperature > 0, grades")
    z = surface(args.table, args.mode, args.smoothing)
    path = Path(args.csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(control_surface_csv(z))
    if args.png:
        fig = plot_control_surface(
            z, title=f"Fuzzy control surface ({args.table} table, {args.mode})")
        save_figure(fig, args.png, close=True)
    info(f"control surface z in [{z.min():.4f}, {z.max():.4f}] grades -> {path}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``vehicle``, ``trim``, ``controller-surface`` on the ``towjax`` subparsers."""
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

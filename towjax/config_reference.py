"""The reference of every configuration key: the tables the reader accepts (the key
tuples of :mod:`towjax.config`), each key with its unit and meaning.

``docs/config-reference.md`` is generated from it (``python docs/gen_config_reference.py``),
and a test checks that every key the reader accepts is described here and nothing
else, so the page cannot drift from the code.
"""

import inspect
import re

from towjax import config as _config

#: (heading, what it applies to, the keys the reader accepts there) in page order.
TABLES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("[cable]", "", _config.CABLE_KEYS),
    ("[water]", "", _config.WATER_KEYS),
    ("[body]", 'type = "point" (default)', _config.POINT_KEYS),
    ("[body]", 'type = "anchor"', _config.ANCHOR_KEYS),
    ("[body]", 'type = "vehicle"', _config.VEHICLE_KEYS),
    ("[[body.fin]]", "a vehicle's lifting surfaces", _config.FIN_KEYS),
    ("[controls]", "a vehicle's fin deflections", _config.CONTROLS_KEYS),
    ("[ship]", "", _config.SHIP_KEYS),
    *(("[current]", f'type = "{kind}"' + (" (default)" if kind == "uniform" else ""), keys)
      for kind, keys in _config.CURRENT_TYPE_KEYS.items()),
    ("[simulation]", "", _config.SIMULATION_KEYS),
    ("[output]", "", _config.OUTPUT_KEYS),
    ("[controller]", 'type = "fuzzy" (default; a vehicle)', _config.FUZZY_KEYS),
    ("[controller]", 'type = "pid"', _config.PID_KEYS),
    ("[command]", 'type = "sine" (default; with a controller)', _config.SINE_KEYS),
    ("[command]", 'type = "schedule"', _config.SCHEDULE_KEYS),
)

#: (heading, key) -> (unit, meaning [default]). A key shared by several variants of a
#: table (``type``, the controller's limits) is described once under its heading.
KEYS: dict[tuple[str, str], tuple[str, str]] = {
    # [cable]
    ("[cable]", "length"): ("m", "unstretched length [600]"),
    ("[cable]", "diameter"): ("m", "hydrodynamic diameter d [0.015]"),
    ("[cable]", "mass_per_length"): ("kg/m", "mass per unit length in air [2.5]"),
    ("[cable]", "EA"): ("N", "axial stiffness [1e7]"),
    ("[cable]", "Cdn"): ("–", "normal drag coefficient, on d [1.5]"),
    ("[cable]", "Cdt"): ("–", "tangential drag coefficient, on the perimeter π d [0.01]"),
    ("[cable]", "Ca_normal"): ("–", "normal added-mass coefficient, on ρ π d²/4 [1]"),
    ("[cable]", "Ca_tangential"): ("–", "tangential added-mass coefficient [0]"),
    ("[cable]", "n_segments"): ("–", "number of segments, an integer from 2 to 100,000 [100]"),
    ("[cable]", "grid_ratio"): ("–", "ds_{j+1}/ds_j from the body toward the ship [1: uniform; "
                                "a vehicle: presets.paper_grid_ratio(n_segments)]"),
    # [water]
    ("[water]", "density"): ("kg/m³", "sea-water density [1025]"),
    ("[water]", "gravity"): ("m/s²", "acceleration of gravity [9.81]"),
    # [body]
    ("[body]", "type"): ("–", '"point" [default], "anchor" or "vehicle"'),
    ("[body]", "mass"): ("kg", "mass in air [point: 530; vehicle: the preset's]"),
    ("[body]", "volume"): ("m³", "displaced volume [point: a sphere of 0.8 m; vehicle: the "
                           "preset's, or from the hull]"),
    ("[body]", "added_mass_coeff"): ("–", "added mass = coeff ρ volume [0.5]"),
    ("[body]", "drag_coeff"): ("–", "quadratic drag ½ ρ Cd A |V_r| V_r [0.5]"),
    ("[body]", "ref_area"): ("m²", "drag reference area A [π 0.4²]"),
    ("[body]", "sphere_diameter"): ("m", "sets volume and ref_area of a sphere (those not "
                                    "given; not with both)"),
    ("[body]", "tension"): ("N", "anchor: cable-end tension of the steady solve"),
    ("[body]", "elevation_deg"): ("deg", "anchor: cable-end elevation of the steady solve"),
    ("[body]", "azimuth_deg"): ("deg", "anchor: cable-end azimuth of the steady solve"),
    ("[body]", "preset"): ("–", '"paper" [default]: start from the paper\'s vehicle; "none": '
                           "from nothing (mass, hull, tow point and fins required)"),
    ("[body]", "cg"): ("m", "centre of gravity [x, y, z], body axes (x forward, y "
                       "starboard, z down; origin at the hull centre)"),
    ("[body]", "cb"): ("m", "centre of buoyancy [x, y, z] [the preset's, or the hull's]"),
    ("[body]", "inertia"): ("kg m²", "3×3 inertia tensor about the CG"),
    ("[body]", "tow_point"): ("m", "where the cable is attached [x, y, z]"),
    ("[body]", "hull_length"): ("m", "hull length"),
    ("[body]", "hull_diameter"): ("m", "hull diameter"),
    ("[body]", "hull_axial_cd"): ("–", "hull axial drag coefficient"),
    ("[body]", "hull_crossflow_cd"): ("–", "hull cross-flow drag coefficient"),
    ("[body]", "added_mass"): ("kg, kg m, kg m²", "6×6 added-mass matrix (surge, sway, heave, "
                               "roll, pitch, yaw) replacing strip theory"),
    ("[body]", "added_mass_file"): ("path", '.npz with the 6×6 array under "added_mass" (e.g. '
                                    "the towjax[bem] cache), relative to the config file"),
    ("[body]", "fin"): ("tables", "the [[body.fin]] tables (fin = [] for no fins)"),
    # [[body.fin]]
    ("[[body.fin]]", "name"): ("–", 'name [fin<i>]'),
    ("[[body.fin]]", "chord"): ("m", "chord (required)"),
    ("[[body.fin]]", "span"): ("m", "span (required)"),
    ("[[body.fin]]", "position"): ("m", "quarter-chord point [x, y, z] (required)"),
    ("[[body.fin]]", "orientation"): ("–", '"horizontal" [default] or "vertical"'),
    ("[[body.fin]]", "movable"): ("bool", "deflected by [controls] or the controller [false]"),
    ("[[body.fin]]", "thickness_ratio"): ("–", "section thickness / chord [Fin's default]"),
    ("[[body.fin]]", "lift_effectiveness"): ("–", "factor on the lift slope [Fin's default]"),
    ("[[body.fin]]", "cd0"): ("–", "section zero-lift drag coefficient [Fin's default]"),
    ("[[body.fin]]", "oswald"): ("–", "Oswald efficiency of the induced drag [Fin's default]"),
    ("[[body.fin]]", "stall_angle_deg"): ("deg", "angle of attack where lift saturates "
                                          "[Fin's default]"),
    # [controls]
    ("[controls]", "delta_main_deg"): ("deg", "main-wing deflection (positive lifts) [paper: 7]"),
    ("[controls]", "delta_tail_deg"): ("deg", "tail deflection (positive lifts the tail: nose "
                                       "down) [paper: 0.4]"),
    ("[controls]", "schedule"): ("s, deg, deg", "[[t, δ_main, δ_tail], …] knots instead of "
                                 "constants (held outside, ship.interpolation between)"),
    # [ship]
    ("[ship]", "manoeuvre"): ("–", '"straight", "turn", "zigzag" or "waypoints" ["turn" when '
                              'a turn_* key is given, else "straight"]'),
    ("[ship]", "speed"): ("m/s", "constant tow-point speed [3.14]"),
    ("[ship]", "interpolation"): ("–", '"linear" [default] or "cosine" between schedule knots'),
    ("[ship]", "speed_schedule"): ("s, m/s", "[[t, speed], …] knots, constant outside; "
                                   "overrides speed"),
    ("[ship]", "heading_deg"): ("deg", "from +X toward +Y (starboard) [0]"),
    ("[ship]", "start_position"): ("m", "tow point at t = 0 [0, 0, 0] (Z down)"),
    ("[ship]", "turn_rate_deg_s"): ("deg/s", "turn rate (+ to starboard); zigzag: reversal "
                                    "rate; waypoints: the largest rate"),
    ("[ship]", "turn_start_s"): ("s", "start of the turn or zig-zag [0]"),
    ("[ship]", "turn_end_s"): ("s", "end of the turn [never; required with cosine]"),
    ("[ship]", "turn_radius_m"): ("m", "turn of this radius (instead of a rate; constant "
                                  "speed)"),
    ("[ship]", "turn_angle_deg"): ("deg", "total heading change of a turn by radius"),
    ("[ship]", "zigzag_amplitude_deg"): ("deg", "heading excursion of each leg"),
    ("[ship]", "zigzag_legs"): ("–", "number of legs, integer ≥ 1"),
    ("[ship]", "zigzag_leg_s"): ("s", "duration of each leg"),
    ("[ship]", "waypoints"): ("m", "[[x, y], …] path, starting at the first"),
    ("[ship]", "heading_time_constant_s"): ("s", "heading response of the path follower [10]"),
    ("[ship]", "acceptance_radius_m"): ("m", "distance at which a waypoint counts as reached "
                                    "[WaypointPath's default]"),
    ("[ship]", "path_dt_s"): ("s", "time step of the precomputed path [0.5]"),
    ("[ship]", "path_t_end_s"): ("s", "length of the precomputed path [simulation.t_end]"),
    ("[ship]", "heave_amplitude"): ("m", "heave of the tow point: amplitude(s) (number or "
                                    "array)"),
    ("[ship]", "heave_period_s"): ("s", "heave period(s)"),
    ("[ship]", "heave_phase_deg"): ("deg", "heave phase(s) [0]"),
    ("[ship]", "heave_spectrum"): ("–", '"jonswap" or "pierson_moskowitz": random heave '
                                   "instead of sines"),
    ("[ship]", "heave_hs"): ("m", "significant wave height of the spectrum"),
    ("[ship]", "heave_tp_s"): ("s", "peak period of the spectrum"),
    ("[ship]", "heave_gamma"): ("–", "JONSWAP peak enhancement [3.3]"),
    ("[ship]", "heave_components"): ("–", "number of spectral components [32]"),
    ("[ship]", "heave_seed"): ("–", "random seed of the phases [0]"),
    ("[ship]", "heave_start_s"): ("s", "heave starts at [0]"),
    ("[ship]", "heave_ramp_s"): ("s", "heave fades in over [0]"),
    # [current]
    ("[current]", "type"): ("–", '"uniform" [default], "shear", "power_law", "table", '
                            '"gauss_markov" or "sinusoidal" (inertial X, Y, Z down)'),
    ("[current]", "velocity"): ("m/s", "uniform current [Ux, Uy, Uz] [0, 0, 0]"),
    ("[current]", "surface_velocity"): ("m/s", "[Ux, Uy] at the surface"),
    ("[current]", "shear"): ("1/s", "[dUx/dz, dUy/dz]"),
    ("[current]", "depth_limit"): ("m", "depth below which the current is constant"),
    ("[current]", "seabed_depth"): ("m", "depth of the seabed (zero current there; the body "
                                    "must be above it)"),
    ("[current]", "exponent"): ("–", "power-law exponent: U(z) = U(0) (1 - z/seabed)^(1/n) [7]"),
    ("[current]", "depths"): ("m", "table depths, increasing"),
    ("[current]", "velocities"): ("m/s", "[[Ux, Uy], …] at the table depths"),
    ("[current]", "seed"): ("–", "random seed of the Gauss-Markov process [0]"),
    ("[current]", "mean_speed"): ("m/s", "mean speed"),
    ("[current]", "speed_sigma"): ("m/s", "standard deviation of the speed"),
    ("[current]", "speed_tau_s"): ("s", "correlation time of the speed"),
    ("[current]", "mean_direction_deg"): ("deg", "mean direction, from +X toward +Y"),
    ("[current]", "direction_sigma_deg"): ("deg", "standard deviation of the direction"),
    ("[current]", "direction_tau_s"): ("s", "correlation time of the direction"),
    ("[current]", "speed_limits"): ("m/s", "[min, max] the speed is clipped to"),
    ("[current]", "dt_s"): ("s", "sampling step of the process [1]"),
    ("[current]", "t_end_s"): ("s", "sampled span, held after [simulation.t_end]"),
    ("[current]", "stationary_start"): ("bool", "start from the stationary distribution "
                                        "[true]"),
    ("[current]", "profile"): ("table", 'depth shape {type = "shear" | "power_law" | "table", '
                               "…} scaling the time-varying part"),
    ("[current]", "amplitudes"): ("m/s", "[[ax, ay], …] of the sinusoids"),
    ("[current]", "periods_s"): ("s", "periods of the sinusoids"),
    ("[current]", "phases_deg"): ("deg", "phases of the sinusoids"),
    ("[current]", "base"): ("table", "a steady current {type = …, …} the sinusoids add to"),
    # [simulation]
    ("[simulation]", "dt"): ("s", "time step [0.1]"),
    ("[simulation]", "t_end"): ("s", "duration, a whole number of output intervals [100]"),
    ("[simulation]", "output_interval"): ("s", "spacing of stored snapshots, a multiple of dt "
                                          "[dt]"),
    ("[simulation]", "scheme"): ("–", '"box" [default] or "generalized_alpha"'),
    ("[simulation]", "rho_inf"): ("–", "generalized-α spectral radius at infinite frequency, "
                                  "in [0, 1]"),
    ("[simulation]", "newton_tol"): ("–", "Newton tolerance on the scaled residual [1e-9]"),
    ("[simulation]", "max_newton_iterations"): ("–", "Newton iterations per step [12]"),
    # [output]
    ("[output]", "directory"): ("path", "where towjax run writes without --out (relative to "
                                "the current directory; earlier results kept unless --force)"),
    ("[output]", "plots"): ("bool", "write the PNG figures [true]"),
    ("[output]", "snapshot_times"): ("s", "times of the cable shapes in cable_snapshots.png "
                                     "[evenly spaced]"),
    # [controller]
    ("[controller]", "type"): ("–", '"fuzzy" [default], "pid" or "none" (open loop)'),
    ("[controller]", "start_s"): ("s", "switch-on; the [controls] deflections are held before "
                                  "[300]"),
    ("[controller]", "delta_limit_deg"): ("deg", "deflection limit, both fins [25]"),
    ("[controller]", "rate_limit_deg_s"): ("deg/s", "deflection-rate limit, both fins [10]"),
    ("[controller]", "mode"): ("–", '"exact" [default] (the paper\'s rule table) or "smooth" '
                               "(differentiable)"),
    ("[controller]", "table"): ("–", '"printed" [default] or "monotone" rule table'),
    ("[controller]", "output_form"): ("–", '"positional" [default] or "incremental"'),
    ("[controller]", "depth_gains"): ("1/m, s/m, deg/grade", "[K_E, K_D, K_U] > 0 [6, 5, 1] "
                                      "(K_U in deg/s per grade, incremental)"),
    ("[controller]", "pitch_gains"): ("grades/deg, grades/(deg/s), deg/grade",
                                      "[K_E, K_D, K_U] > 0 [3, 3, 0.2]"),
    ("[controller]", "integral_gains"): ("deg/(m s), deg/(deg s)", "[K_I depth, K_I pitch] ≥ 0 "
                                         "of the positional form: delta -= K_I int E dt "
                                         "[0, 0]"),
    ("[controller]", "smoothing"): ("grades", "temperature of the smooth mode [0.05]"),
    ("[controller]", "depth"): ("deg/m, deg/(m s), deg/(m/s)", "PID [kp, ki, kd] ≥ 0 "
                                "[6, 0.05, 3]"),
    ("[controller]", "pitch"): ("deg/deg, deg/(deg s), deg/(deg/s)", "PID [kp, ki, kd] ≥ 0 "
                                "[1, 0, 0.2]"),
    # [command]
    ("[command]", "type"): ("–", '"sine" [default] or "schedule"'),
    ("[command]", "h0"): ("m", "mean commanded depth [253.6]"),
    ("[command]", "amplitude_m"): ("m", "amplitude A of h_d = h0 + A sin(2π t / T) [10]"),
    ("[command]", "period_s"): ("s", "period T [600]"),
    ("[command]", "start_s"): ("s", "the command starts (h_d = h0 before) [300]"),
    ("[command]", "pitch_deg"): ("deg", "commanded pitch [0]"),
    ("[command]", "points"): ("s, m, deg", "[[t, h_d, θ_d], …] knots, times strictly "
                              "increasing, held outside"),
    ("[command]", "interpolation"): ("–", '"linear" [default] or "cosine" between knots'),
}


def ship_use(key: str) -> str:
    """The manoeuvres a ``[ship]`` key applies to (``all`` or a list)."""
    use = _config.SHIP_KEY_USE[key]
    return "all" if use is None else ", ".join(use)


def markdown() -> str:
    """The reference as a Markdown page (``docs/config-reference.md``)."""
    lines = ["# Configuration reference", "",
             "<!-- generated by docs/gen_config_reference.py from towjax/config_reference.py; "
             "do not edit -->", "",
             "Every key `towjax` reads from a configuration file, by table. Units are SI "
             "(angles in degrees where the key ends in `_deg`); every key is optional "
             "unless marked required, and defaults are in brackets. An unknown table or key "
             "is an error naming it. How keys interact is at the end of the page.", ""]
    for heading, applies, keys in TABLES:
        title = f"`{heading}`" + (f" — {applies}" if applies else "")
        lines += [f"## {title}", ""]
        if heading == "[ship]":
            lines += ["| key | unit | meaning [default] | manoeuvres |", "|---|---|---|---|"]
        else:
            lines += ["| key | unit | meaning [default] |", "|---|---|---|"]
        for key in keys:
            unit, meaning = KEYS[heading, key]
            meaning = meaning.replace("|", "\\|")
            row = f"| `{key}` | {unit} | {meaning} |"
            lines.append(row + (f" {ship_use(key)} |" if heading == "[ship]" else ""))
        lines.append("")
    lines += ["## How keys interact", "", _interactions(), ""]
    return "\n".join(lines)


def _interactions() -> str:
    """The part of :mod:`towjax.config`'s docstring on keys that interact, in Markdown."""
    doc = inspect.cleandoc(_config.__doc__)
    text = doc[doc.index("Choices where the keys interact:") + len("Choices where the keys "
                                                                    "interact:"):].strip()
    text = re.sub(r":\w+:`~?([\w.]+)`", lambda m: f"`{m.group(1).split('.')[-1]}`", text)
    return text.replace("``", "`")

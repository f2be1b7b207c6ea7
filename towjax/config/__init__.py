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
    [body]        type = "point" (default), "anchor" or "vehicle"
                  point:  mass (kg), volume (m^3), added_mass_coeff, drag_coeff,
                          ref_area (m^2), sphere_diameter (m)
                  anchor: tension (N), elevation_deg, azimuth_deg (steady end values)
                  vehicle: preset = "paper" (default) | "none"; overrides mass (kg),
                          volume (m^3), cg = [x, y, z], cb = [x, y, z] (m),
                          inertia = 3x3 (kg m^2, about the CG), tow_point = [x, y, z]
                          (m), hull_length, hull_diameter (m), hull_axial_cd,
                          hull_crossflow_cd, added_mass = 6x6 (kg, kg m, kg m^2) or
                          added_mass_file = "path.npz" (array under key "added_mass")
    [[body.fin]]  (vehicle) name, chord (m), span (m), position = [x, y, z] (m),
                  orientation = "horizontal" | "vertical", movable (bool),
                  thickness_ratio, lift_effectiveness, cd0, oswald, stall_angle_deg
    [controls]    (vehicle) delta_main_deg, delta_tail_deg (constant deflections, deg),
                  or schedule = [[t_s, delta_main_deg, delta_tail_deg], ...] (knots)
    [ship]        manoeuvre = "straight" | "turn" | "zigzag" | "waypoints" (default
                  "turn" when a turn_* key is given, else "straight"); speed (m/s),
                  heading_deg (from +X toward +Y, i.e. to starboard),
                  speed_schedule = [[t_s, speed_m_s], ...] (knots; overrides speed),
                  interpolation = "linear" | "cosine" (speed and heading schedules),
                  start_position = [x, y, z] (m, Z down)
                  turn:   turn_rate_deg_s, turn_start_s, turn_end_s (+ to starboard), or
                          turn_radius_m (m), turn_angle_deg (deg), turn_start_s
                  zigzag: zigzag_amplitude_deg, turn_rate_deg_s (reversal rate),
                          zigzag_legs (integer >= 1), zigzag_leg_s (s), turn_start_s
                  waypoints: waypoints = [[x, y], ...] (m), speed, turn_rate_deg_s
                          (largest), heading_time_constant_s (10), acceptance_radius_m,
                          path_dt_s (0.5), path_t_end_s (simulation.t_end)
                  heave (any manoeuvre): heave_amplitude (m), heave_period_s (s),
                          heave_phase_deg (numbers or arrays), or heave_spectrum =
                          "jonswap" | "pierson_moskowitz", heave_hs (m), heave_tp_s (s),
                          heave_gamma, heave_components (32), heave_seed (0); and
                          heave_start_s, heave_ramp_s (s)
    [current]     type = "uniform" (default) | "shear" | "power_law" | "table" |
                  "gauss_markov" | "sinusoidal" (inertial X, Y, Z-down; m/s, depth z m)
                  uniform:   velocity = [Ux, Uy, Uz]
                  shear:     surface_velocity = [Ux, Uy], shear = [dUx/dz, dUy/dz] (1/s),
                             depth_limit (m, constant below)
                  power_law: surface_velocity, seabed_depth (m), exponent (7)
                  table:     depths = [z, ...] (m, increasing), velocities = [[Ux, Uy], ...]
                  gauss_markov: seed (0), mean_speed (m/s), speed_sigma (m/s), speed_tau_s,
                             mean_direction_deg, direction_sigma_deg, direction_tau_s,
                             speed_limits = [min, max] (m/s), dt_s (1), t_end_s
                             (simulation.t_end), stationary_start (true), profile = {...}
                  sinusoidal: amplitudes = [[ax, ay], ...] (m/s), periods_s, phases_deg,
                             base = {type = ..., ...}, profile = {...}
                  profile (a table): type = "shear" | "power_law" | "table" and its keys
    [simulation]  dt (s), t_end (s), output_interval (s), scheme = "box" |
                  "generalized_alpha", rho_inf (generalized-alpha only, in [0, 1]),
                  newton_tol, max_newton_iterations
    [output]      directory (where ``towjax run`` writes when --out is not given),
                  plots (bool), snapshot_times = [t_s, ...] (cable-shape plot)
    [controller]  (vehicle) type = "fuzzy" (default) | "pid" | "none"; start_s (s),
                  delta_limit_deg (deg), rate_limit_deg_s (deg/s)
                  fuzzy: mode = "exact" | "smooth", table = "printed" | "monotone",
                         output_form = "positional" | "incremental",
                         depth_gains = [K_E 1/m, K_D s/m, K_U deg/grade],
                         pitch_gains = [K_E grades/deg, K_D grades/(deg/s), K_U deg/grade],
                         (K_U in deg/s per grade for the incremental form),
                         integral_gains = [K_I deg/(m s), K_I deg/(deg s)] (positional
                         form: delta -= K_I int E dt; default [0, 0]),
                         smoothing (grades, smooth mode)
                  pid:   depth = [kp deg/m, ki deg/(m s), kd deg/(m/s)],
                         pitch = [kp, ki, kd] (deg per deg: rad/rad, 1/s, s)
    [command]     (vehicle, with a controller) type = "sine" (default) | "schedule"
                  sine: h0 (m), amplitude_m (m), period_s (s), start_s (s), pitch_deg
                  schedule: points = [[t_s, depth_m, pitch_deg], ...] (knots),
                            interpolation = "linear" (default) | "cosine"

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
- Manoeuvres (:mod:`towjax.ship`, docs/currents-and-manoeuvres.md): a turn of
  given radius is :meth:`~towjax.ship.ShipMotion.turn_by` (heading rate speed /
  radius; needs a constant speed); a zig-zag is
  :meth:`~towjax.ship.ShipMotion.zigzag` (each leg lasts zigzag_leg_s, at least
  the reversal turn 2 zigzag_amplitude_deg / turn_rate_deg_s); waypoints are a
  :class:`~towjax.ship.WaypointPath` starting at waypoints[0] (``heading_deg``,
  ``speed_schedule`` and ``start_position`` do not apply). Heave keys wrap the
  ship in a :class:`~towjax.ship.HeavingShip`; the steady state uses S(0), so
  start the heave later (``heave_start_s``) or fade it in (``heave_ramp_s``).
- Currents (:mod:`towjax.currents`): the ``gauss_markov`` and ``sinusoidal`` types
  take an optional depth ``profile`` table (its shape U(z).U(0)/|U(0)|^2 scales the
  time-varying part); ``base`` is any other current type. A Gauss-Markov current
  is sampled with ``jax.random.PRNGKey(seed)`` on [0, t_end_s] and held after.
- Relative paths: ``output.directory`` is relative to the current directory,
  ``body.added_mass_file`` relative to the configuration file's folder.

The vehicle (``[body] type = "vehicle"``, a :class:`~towjax.vehicle.Vehicle`; body
axes x forward, y starboard, z down, origin at the hull centre):

- ``preset = "paper"`` starts from :func:`towjax.presets.paper_vehicle` (the
  paper's Table 1 with the calibrated volume and CG) and every key given replaces
  the preset's value. ``preset = "none"`` starts from nothing: ``mass``,
  ``hull_length``, ``hull_diameter``, ``tow_point`` and the ``[[body.fin]]``
  tables are required (``fin = []`` for a body without fins); ``volume``, ``cb``,
  ``cg``, ``inertia`` and the added mass not given are derived from the geometry
  as :class:`~towjax.vehicle.Vehicle` documents, and the drag coefficients take its
  defaults.
- ``[[body.fin]]`` tables, when given, replace the preset's fins. Each needs
  ``chord``, ``span`` and ``position``; ``name`` defaults to ``fin<i>``,
  ``orientation`` to "horizontal", ``movable`` to false and the section
  coefficients to :class:`~towjax.vehicle.Fin`'s defaults.
- ``[controls]`` gives the deflections (deg; the TOML values are converted to rad)
  of the two movable fins in their order among the fins: the first is the main
  wing (``delta_main_deg``), the second the tail (``delta_tail_deg``). Positive
  deflections push the fin toward -z (docs/model.md: the towed vehicle). Constant values or a
  ``schedule`` of knots, held before the first and after the last knot and
  interpolated as ``ship.interpolation`` says; not both. A key not given takes
  the preset's value (paper: 7.0 and 0.4 deg) or 0. Without ``[controls]`` a
  vehicle whose movable-fin count is not two has every movable fin at 0.
- ``[controller]`` closes the loop (:class:`~towjax.closed_loop.ControlLoop`,
  ``RunConfig.loop``): before ``start_s`` (default 300) the ``[controls]``
  deflections are held, from then on the controller sets both movable fins
  (the vehicle must have two). The defaults are the paper scenario's
  (:data:`towjax.presets.PAPER_GAINS`, :data:`towjax.presets.PAPER_PID_GAINS`;
  limits 25 deg and 10 deg/s); fuzzy gains must be > 0, PID gains >= 0.
  ``type = "none"`` (or no ``[controller]`` section) is the open loop; it takes
  no other key, and ``[command]`` is then an error (it would have no effect).
  Without ``[command]`` the command is the paper's h_d = 253.6 + 10 sin(2 pi t /
  600) m from t = 300 s, theta_d = 0. A schedule's knot times must be strictly
  increasing; the command is held before the first and after the last knot.
- For a vehicle the default ``cable.grid_ratio`` is
  :func:`towjax.presets.paper_grid_ratio` (n_segments) (segments refined toward
  the vehicle) instead of 1.
"""

from towjax.config.keys import (  # the key tuples and limits
    ANCHOR_KEYS,
    CABLE_KEYS,
    CONTROLLER_COMMON,
    CONTROLS_KEYS,
    CURRENT_KEYS,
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
from towjax.config.reader import Section, read_toml
from towjax.config.scenarios import distribution_for_config
from towjax.config.sections import config_from_dict, load_config
from towjax.config.types import OutputSettings, RunConfig, make_scheme
from towjax.config.writer import dump_toml, fin_tables

__all__ = ["ANCHOR_KEYS", "CABLE_KEYS", "CONTROLLER_COMMON", "CONTROLS_KEYS",
           "CURRENT_KEYS", "CURRENT_TYPES", "CURRENT_TYPE_KEYS", "FIN_KEYS",
           "FUZZY_KEYS", "HEAVE_KEYS", "HEAVE_SINE_KEYS", "HEAVE_SPECTRUM_KEYS",
           "MANOEUVRES", "MAX_SEGMENTS", "OPEN_TURN_END_S", "OUTPUT_KEYS", "PID_KEYS",
           "POINT_KEYS", "PROFILE_TYPES", "SCHEDULE_KEYS", "SECTIONS", "SHIP_KEYS",
           "SHIP_KEY_USE", "SIMULATION_KEYS", "SINE_KEYS", "VEHICLE_KEYS",
           "VEHICLE_PRESETS", "WATER_KEYS", "OutputSettings", "RunConfig", "Section",
           "config_from_dict", "distribution_for_config", "dump_toml", "fin_tables",
           "load_config", "make_scheme", "read_toml"]

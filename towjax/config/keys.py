"""The keys of every configuration table (what the reader accepts; the reference in
:mod:`towjax.config_reference` documents each), and the configuration's limits."""

#: Turn end used when ``turn_end_s`` is not given (s): the turn never ends.
OPEN_TURN_END_S = 1.0e9

#: The most cable segments a configuration may ask for (a block-tridiagonal system of
#: 6 (N + 1) unknowns per step; 10^5 segments is far beyond any tow on a CPU).
MAX_SEGMENTS = 100_000

CABLE_KEYS = ("length", "diameter", "mass_per_length", "EA", "Cdn", "Cdt", "Ca_normal",
               "Ca_tangential", "n_segments", "grid_ratio")
WATER_KEYS = ("density", "gravity")
POINT_KEYS = ("type", "mass", "volume", "added_mass_coeff", "drag_coeff", "ref_area",
               "sphere_diameter")
ANCHOR_KEYS = ("type", "tension", "elevation_deg", "azimuth_deg")
VEHICLE_KEYS = ("type", "preset", "mass", "volume", "cg", "cb", "inertia", "tow_point",
                 "hull_length", "hull_diameter", "hull_axial_cd", "hull_crossflow_cd",
                 "added_mass", "added_mass_file", "fin")
FIN_KEYS = ("name", "chord", "span", "position", "orientation", "movable", "thickness_ratio",
             "lift_effectiveness", "cd0", "oswald", "stall_angle_deg")
CONTROLS_KEYS = ("delta_main_deg", "delta_tail_deg", "schedule")
#: Vehicle presets of ``body.preset``.
VEHICLE_PRESETS = ("paper", "none")
#: Ship manoeuvres of ``ship.manoeuvre``.
MANOEUVRES = ("straight", "turn", "zigzag", "waypoints")
HEAVE_SINE_KEYS = ("heave_amplitude", "heave_period_s", "heave_phase_deg")
HEAVE_SPECTRUM_KEYS = ("heave_spectrum", "heave_hs", "heave_tp_s", "heave_gamma",
                        "heave_components", "heave_seed")
HEAVE_KEYS = (*HEAVE_SINE_KEYS, *HEAVE_SPECTRUM_KEYS, "heave_start_s", "heave_ramp_s")
#: [ship] keys and the manoeuvres they apply to (None: all).
SHIP_KEY_USE: dict[str, tuple[str, ...] | None] = {
    "manoeuvre": None, "speed": None, "interpolation": None,
    "speed_schedule": ("straight", "turn", "zigzag"),
    "heading_deg": ("straight", "turn", "zigzag"),
    "start_position": ("straight", "turn", "zigzag"),
    "turn_rate_deg_s": ("turn", "zigzag", "waypoints"),
    "turn_start_s": ("turn", "zigzag"), "turn_end_s": ("turn",),
    "turn_radius_m": ("turn",), "turn_angle_deg": ("turn",),
    "zigzag_amplitude_deg": ("zigzag",), "zigzag_legs": ("zigzag",), "zigzag_leg_s": ("zigzag",),
    "waypoints": ("waypoints",), "heading_time_constant_s": ("waypoints",),
    "acceptance_radius_m": ("waypoints",), "path_dt_s": ("waypoints",),
    "path_t_end_s": ("waypoints",),
    **{k: None for k in HEAVE_KEYS},
}
SHIP_KEYS = tuple(SHIP_KEY_USE)
#: Current models of ``current.type``.
CURRENT_TYPES = ("uniform", "shear", "power_law", "table", "gauss_markov", "sinusoidal")
#: Depth models allowed as ``current.profile`` (and as ``current.base`` with the others).
PROFILE_TYPES = ("shear", "power_law", "table")
CURRENT_TYPE_KEYS: dict[str, tuple[str, ...]] = {
    "uniform": ("type", "velocity"),
    "shear": ("type", "surface_velocity", "shear", "depth_limit"),
    "power_law": ("type", "surface_velocity", "seabed_depth", "exponent"),
    "table": ("type", "depths", "velocities"),
    "gauss_markov": ("type", "seed", "mean_speed", "speed_sigma", "speed_tau_s",
                     "mean_direction_deg", "direction_sigma_deg", "direction_tau_s",
                     "speed_limits", "dt_s", "t_end_s", "stationary_start", "profile"),
    "sinusoidal": ("type", "amplitudes", "periods_s", "phases_deg", "base", "profile"),
}
CURRENT_KEYS = CURRENT_TYPE_KEYS["uniform"]
SIMULATION_KEYS = ("dt", "t_end", "output_interval", "scheme", "rho_inf", "newton_tol",
                    "max_newton_iterations")
OUTPUT_KEYS = ("directory", "plots", "snapshot_times")
CONTROLLER_COMMON = ("type", "start_s", "delta_limit_deg", "rate_limit_deg_s")
FUZZY_KEYS = (*CONTROLLER_COMMON, "mode", "table", "output_form", "depth_gains",
               "pitch_gains", "integral_gains", "smoothing")
PID_KEYS = (*CONTROLLER_COMMON, "depth", "pitch")
SINE_KEYS = ("type", "h0", "amplitude_m", "period_s", "start_s", "pitch_deg")
SCHEDULE_KEYS = ("type", "points", "interpolation")
SECTIONS = ("cable", "water", "body", "ship", "current", "controls", "controller", "command",
            "simulation", "output")

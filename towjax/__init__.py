"""towjax: a differentiable simulator of an underwater towed system in JAX.

The physics follows ``docs/model.md`` (the model as implemented): an Ablow & Schechter
cable discretised with Burgess's box scheme (or the generalized-alpha method),
coupled through a pluggable *terminal* (a point body, an anchor, later the 6-DOF
vehicle) and driven by the ship's tow-point velocity. Everything is float64.
"""

import jax

from towjax import _xla  # noqa: F401  (sets XLA CPU options before the backend starts)

jax.config.update("jax_enable_x64", True)

from towjax import _cache  # noqa: E402

#: Where compiled programs are kept between runs (None: off); see ``towjax._cache``.
compilation_cache_dir = _cache.enable()

from towjax import montecarlo, presets, status  # noqa: E402, F401
from towjax._version import __version__  # noqa: E402, F401  (towjax.__version__)
from towjax._xla import RUN_COMPILE_OPTIONS  # noqa: E402
from towjax.cable import Cable  # noqa: E402
from towjax.config import RunConfig, config_from_dict, load_config  # noqa: E402
from towjax.currents import (  # noqa: E402
    GaussMarkovCurrent,
    LinearShearCurrent,
    PowerLawCurrent,
    SinusoidalCurrent,
    SumCurrent,
    TabulatedCurrent,
    UniformCurrent,
)
from towjax.errors import (  # noqa: E402
    ConfigError,
    ConvergenceError,
    OutOfWaterError,
    RunInterrupted,
    SlackCableError,
    TowjaxError,
)
from towjax.montecarlo import montecarlo as run_montecarlo  # noqa: E402
from towjax.problem import Problem, closed_loop_run, compile_ahead, simulate, solve  # noqa: E402
from towjax.schedules import Schedule  # noqa: E402
from towjax.schemes import BoxScheme, GeneralizedAlpha  # noqa: E402
from towjax.ship import Heave, HeavingShip, ShipMotion, WaypointPath  # noqa: E402
from towjax.steady import SteadyState, steady_state  # noqa: E402
from towjax.system import TowSystem, Water  # noqa: E402
from towjax.terminals import Anchor, PointBody  # noqa: E402
from towjax.trajectory import Results, Trajectory, check_trajectory  # noqa: E402
from towjax.validation import validate_system  # noqa: E402
from towjax.vehicle import Fin, Vehicle  # noqa: E402

__all__ = [
    "GaussMarkovCurrent",
    "Heave",
    "HeavingShip",
    "LinearShearCurrent",
    "PowerLawCurrent",
    "SinusoidalCurrent",
    "SumCurrent",
    "TabulatedCurrent",
    "Trajectory",
    "Problem",
    "solve",
    "compile_ahead",
    "WaypointPath",
    "check_trajectory",
    "closed_loop_run",
    "Anchor",
    "BoxScheme",
    "Cable",
    "Fin",
    "Schedule",
    "Vehicle",
    "montecarlo",
    "run_montecarlo",
    "presets",
    "ConfigError",
    "ConvergenceError",
    "GeneralizedAlpha",
    "OutOfWaterError",
    "PointBody",
    "Results",
    "RunConfig",
    "RunInterrupted",
    "ShipMotion",
    "SlackCableError",
    "SteadyState",
    "TowSystem",
    "TowjaxError",
    "UniformCurrent",
    "Water",
    "config_from_dict",
    "load_config",
    "simulate",
    "steady_state",
    "validate_system",
    "RUN_COMPILE_OPTIONS",
]


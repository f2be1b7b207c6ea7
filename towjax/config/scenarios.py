"""The Monte Carlo distribution a configuration is sampled with
(:func:`distribution_for_config`: ``towjax montecarlo`` and robust tuning)."""

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from towjax.config.reader import read_toml
from towjax.currents import GaussMarkovCurrent, UniformCurrent
from towjax.errors import ConfigError
from towjax.montecarlo.distributions import (
    CurrentDistribution,
    Fixed,
    ScenarioDistribution,
    Uniform,
)


def _raw_current_table(cfg) -> dict | None:
    """The ``[current]`` table of the file ``cfg`` was read from (None: no such section)."""
    if cfg.source is None:
        return None
    data = read_toml(cfg.source)
    table = data.get("current")
    return dict(table) if isinstance(table, Mapping) else None


def distribution_for_config(cfg, *, max_current_speed: float = 0.5,
                            parameters: Mapping[str, Any] | None = None
                            ) -> tuple[ScenarioDistribution, int, str]:
    """The distribution a :class:`~towjax.config.RunConfig` is sampled with.

    - No ``[current]`` section (e.g. ``examples/paper.toml``): the default random
      current (:class:`CurrentDistribution`, mean speed uniform on 0 to
      ``max_current_speed`` m/s, any direction).
    - ``[current]`` of type ``gauss_markov``: its statistics (mean speed, direction,
      sigmas, correlation times, limits, grid, profile), a fresh realisation per
      scenario (its ``seed`` is not used).
    - Any other ``[current]``: kept as a deterministic base current, with the default
      random current added to it.

    ``parameters``: more ``{path: distribution}`` (see :class:`ScenarioDistribution`).
    Returns ``(distribution, steady_passes, description)``; steady_passes is 3 when the
    current varies with depth, else 1.
    """
    vmax = float(max_current_speed)
    if not (math.isfinite(vmax) and vmax >= 0.0):
        raise ConfigError("--max-current-speed", max_current_speed, "must be a finite "
                          "number >= 0 (m/s)")
    params = dict(parameters or {})
    table = _raw_current_table(cfg)
    current = cfg.system.current
    no_section = table is None and (cfg.source is not None or (
        isinstance(current, UniformCurrent)
        and not np.any(np.asarray(current.velocity_xyz) != 0.0)))
    if no_section:
        dist = CurrentDistribution(mean_speed=Uniform(0.0, vmax))
        return (ScenarioDistribution(current=dist, parameters=params), 1,
                f"default random current (Gauss-Markov, mean speed U(0, {vmax:g}) m/s, "
                "any direction)")
    if isinstance(current, GaussMarkovCurrent) and table is not None:
        t = table
        limits = t.get("speed_limits")
        dist = CurrentDistribution(
            mean_speed=Fixed(float(t["mean_speed"])),
            speed_sigma=Fixed(float(t.get("speed_sigma", 0.0))),
            speed_tau=Fixed(float(t.get("speed_tau_s", 1.0))),
            mean_direction=Fixed(math.radians(float(t.get("mean_direction_deg", 0.0)))),
            direction_sigma=Fixed(math.radians(float(t.get("direction_sigma_deg", 0.0)))),
            direction_tau=Fixed(float(t.get("direction_tau_s", 1.0))),
            profile=current.profile, grid_dt=float(t.get("dt_s", 1.0)),
            speed_limits=None if limits is None else (float(limits[0]), float(limits[1])),
            stationary_start=bool(t.get("stationary_start", True)))
        return (ScenarioDistribution(current=dist, parameters=params),
                1 if current.profile is None else 3,
                "the configured Gauss-Markov current, a new realisation per scenario")
    dist = CurrentDistribution(mean_speed=Uniform(0.0, vmax), base=current)
    return (ScenarioDistribution(current=dist, parameters=params),
            1 if isinstance(current, UniformCurrent) else 3,
            f"the configured {type(current).__name__} plus the default random current "
            f"(mean speed U(0, {vmax:g}) m/s)")
